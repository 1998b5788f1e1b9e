#!/usr/bin/env bash
# OME-Zarr streamed in place (issue 29 item 2), not in CI. Writes (once, kept in $WORK) an OME-Zarr
# 0.4 group of 4 levels, 1024^3 uint8 at level 0 (1 GiB) in 128^3 chunks, generated chunk by chunk
# by python3-zarr: a heart-like shell (a noisy ellipsoidal wall and a few thinner inner walls) in
# an empty box. Then: `sparsecast index` (time, size), `render --budget` 1/8 of level 0 in place and
# from the converted .scv side by side (the first image: `stream --frames 1`; the complete still:
# `render`), and whether the budget image draws every pixel that the full-budget image lights.
# Run under the build lock: flock /tmp/sparsecast-build.lock tools/bench_zarr_inplace.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-build/sparsecast}
WORK=${WORK:-/tmp/sparsecast-bench-zarr-inplace}
N=${N:-1024}
BUDGET=${BUDGET:-$((N * N * N / 8))}
VIEW="--size 512x512 --device cpu --tf ramp:90:255"
mkdir -p "$WORK"
DATA=$WORK/heart.zarr
if [ ! -f "$DATA/.zattrs" ]; then
  /usr/bin/python3 - "$DATA" "$N" <<'PY'
import sys, numpy as np, zarr
from numcodecs import Blosc
out, n = sys.argv[1], int(sys.argv[2])
c = 128
g = zarr.open_group(out, mode="w")
levels = 4
arrays = [g.create_dataset(str(l), shape=(n >> l,) * 3, chunks=(c, c, c), dtype=np.uint8,
                           compressor=Blosc(cname="zstd", clevel=3, shuffle=Blosc.BITSHUFFLE), write_empty_chunks=False)
          for l in range(levels)]
def field(z, y, x):  # coordinates in [0, 1): the wall of an ellipsoid and two inner walls
    r = np.sqrt(((z - 0.5) / 0.42) ** 2 + ((y - 0.5) / 0.36) ** 2 + ((x - 0.5) / 0.45) ** 2)
    wall = np.abs(r - 0.85) < 0.07
    septum = (np.abs(x - 0.5) < 0.012) & (r < 0.85)
    valve = (np.abs(z - 0.62) < 0.01) & (r < 0.6)
    v = np.zeros(r.shape, np.uint8)
    m = wall | septum | valve
    noise = (np.sin(x * 431.0) * np.cos(y * 377.0) * np.sin(z * 293.0) * 40).astype(np.int16)
    v[m] = (150 + noise[m]).astype(np.uint8)
    return v
for l, a in enumerate(arrays):
    m = n >> l
    for z0 in range(0, m, c):
        for y0 in range(0, m, c):
            for x0 in range(0, m, c):
                s = min(c, m - z0)
                z, y, x = np.meshgrid(*[(np.arange(o, o + s) + 0.5) / m for o in (z0, y0, x0)], indexing="ij")
                a[z0:z0 + s, y0:y0 + s, x0:x0 + s] = field(z, y, x)
axes = [{"name": k, "type": "space", "unit": "micrometer"} for k in "zyx"]
g.attrs["multiscales"] = [{"version": "0.4", "name": "heart", "axes": axes, "datasets": [
    {"path": str(l), "coordinateTransformations": [{"type": "scale", "scale": [2.0 ** l] * 3}]} for l in range(levels)]}]
PY
fi
echo "data: $(du -sb "$DATA" --exclude=.sparsecast-index.scv | cut -f1) bytes stored, $((N * N * N)) bytes at level 0"
rm -f "$DATA/.sparsecast-index.scv"
t0=$(date +%s.%N); $BIN index "$DATA"; t1=$(date +%s.%N)
echo "index build: $(echo "$t1 - $t0" | bc) s wall, $(stat -c %s "$DATA/.sparsecast-index.scv") bytes"
if [ ! -f "$WORK/heart.scv" ]; then
  t0=$(date +%s.%N); $BIN convert "$DATA" -o "$WORK/heart.scv" --force; t1=$(date +%s.%N)
  echo "convert: $(echo "$t1 - $t0" | bc) s, $(stat -c %s "$WORK/heart.scv") bytes"
fi
for input in "$DATA" "$WORK/heart.scv"; do
  name=$(basename "$input")
  t0=$(date +%s.%N)
  $BIN stream "$input" $VIEW --budget $BUDGET --views 1 --frames 1 --json "$WORK/$name.stream.json" >/dev/null
  t1=$(date +%s.%N)
  $BIN render "$input" $VIEW --budget $BUDGET --residency sparse -o "$WORK/$name.budget.png" --stats "$WORK/$name.stats.json"
  t2=$(date +%s.%N)
  echo "$name: first image (stream --frames 1) $(echo "$t1 - $t0" | bc) s, complete still (render --budget $BUDGET) $(echo "$t2 - $t1" | bc) s"
done
$BIN render "$WORK/heart.scv" $VIEW --residency sparse -o "$WORK/full.png"
/usr/bin/python3 - "$WORK" <<'PY'
import sys, zlib, struct
def alpha(path):  # 8-bit RGBA PNG -> alpha bytes (filters undone)
    data = open(path, "rb").read(); i = 8; idat = b""; w = h = 0
    while i < len(data):
        n, t = struct.unpack(">I4s", data[i:i + 8]); body = data[i + 8:i + 8 + n]; i += 12 + n
        if t == b"IHDR": w, h = struct.unpack(">II", body[:8])
        if t == b"IDAT": idat += body
    raw = zlib.decompress(idat); out = []; prev = bytearray(w * 4); p = 0
    for y in range(h):
        f = raw[p]; row = bytearray(raw[p + 1:p + 1 + w * 4]); p += 1 + w * 4
        for x in range(w * 4):
            a = row[x - 4] if x >= 4 else 0; b = prev[x]; c = prev[x - 4] if x >= 4 else 0
            if f == 1: row[x] = (row[x] + a) & 255
            elif f == 2: row[x] = (row[x] + b) & 255
            elif f == 3: row[x] = (row[x] + (a + b) // 2) & 255
            elif f == 4:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                row[x] = (row[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        out.append(bytes(row[3::4])); prev = row
    return b"".join(out)
full = alpha(sys.argv[1] + "/full.png")
for name in ("heart.zarr", "heart.scv"):
    got = alpha(sys.argv[1] + "/" + name + ".budget.png")
    lit = sum(1 for a in full if a); missing = sum(1 for a, b in zip(full, got) if a and not b)
    print(f"{name}: {lit} pixels lit at full budget, {missing} of them dark at the 1/8 budget")
PY
