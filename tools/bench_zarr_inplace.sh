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
def field(z, y, x):  # broadcast coordinates in [0, 1): the wall of an ellipsoid and two inner walls
    r = np.sqrt(((z - 0.5) / 0.42) ** 2 + ((y - 0.5) / 0.36) ** 2 + ((x - 0.5) / 0.45) ** 2)
    m = (np.abs(r - 0.85) < 0.07) | ((np.abs(x - 0.5) < 0.012) & (r < 0.85)) | ((np.abs(z - 0.62) < 0.01) & (r < 0.6))
    noise = np.sin(x * 431.0) * np.cos(y * 377.0) * np.sin(z * 293.0) * 40
    return np.where(m, 150 + noise, 0).astype(np.uint8)
def nearest_r(lo, hi):  # r of the box's point nearest the centre: nothing beyond 0.92
    c = [min(max(0.5, l), h) for l, h in zip(lo, hi)]
    return np.sqrt(((c[0] - 0.5) / 0.42) ** 2 + ((c[1] - 0.5) / 0.36) ** 2 + ((c[2] - 0.5) / 0.45) ** 2)
for l, a in enumerate(arrays):
    m = n >> l
    for z0 in range(0, m, c):
        for y0 in range(0, m, c):
            for x0 in range(0, m, c):
                s = min(c, m - z0)
                if nearest_r([z0 / m, y0 / m, x0 / m], [(z0 + s) / m, (y0 + s) / m, (x0 + s) / m]) > 0.92:
                    continue  # empty: not stored (the fill value, 0)
                ax = [((np.arange(o, o + s) + 0.5) / m).astype(np.float32) for o in (z0, y0, x0)]
                a[z0:z0 + s, y0:y0 + s, x0:x0 + s] = field(ax[0][:, None, None], ax[1][None, :, None], ax[2][None, None, :])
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
  $BIN stream "$input" $VIEW --budget $BUDGET --views 1 --tf-changes 0 --frames 1 --json "$WORK/$name.stream.json" >/dev/null
  t1=$(date +%s.%N)
  $BIN render "$input" $VIEW --budget $BUDGET --residency sparse -o "$WORK/$name.budget.png" --stats "$WORK/$name.stats.json"
  t2=$(date +%s.%N)
  echo "$name: first image (stream --frames 1) $(echo "$t1 - $t0" | bc) s, complete still (render --budget $BUDGET) $(echo "$t2 - $t1" | bc) s"
done
$BIN render "$WORK/heart.scv" $VIEW --residency sparse -o "$WORK/full.png"
/usr/bin/python3 - "$WORK" <<'PY'
import sys, zlib, struct
def lit(path):  # 8-bit RGB PNG (render writes colour type 2 over black) -> per pixel: drawn or not
    data = open(path, "rb").read(); i = 8; idat = b""; w = h = 0
    while i < len(data):
        n, t = struct.unpack(">I4s", data[i:i + 8]); body = data[i + 8:i + 8 + n]; i += 12 + n
        if t == b"IHDR": w, h = struct.unpack(">II", body[:8])
        if t == b"IDAT": idat += body
    raw = zlib.decompress(idat); out = []; prev = bytearray(w * 3); p = 0
    for y in range(h):
        f = raw[p]; row = bytearray(raw[p + 1:p + 1 + w * 3]); p += 1 + w * 3
        for x in range(w * 3):
            a = row[x - 3] if x >= 3 else 0; b = prev[x]; c = prev[x - 3] if x >= 3 else 0
            if f == 1: row[x] = (row[x] + a) & 255
            elif f == 2: row[x] = (row[x] + b) & 255
            elif f == 3: row[x] = (row[x] + (a + b) // 2) & 255
            elif f == 4:
                pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                row[x] = (row[x] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        out.extend(max(row[i:i + 3]) > 0 for i in range(0, w * 3, 3)); prev = row
    return out
full = lit(sys.argv[1] + "/full.png")
for name in ("heart.zarr", "heart.scv"):
    got = lit(sys.argv[1] + "/" + name + ".budget.png")
    drawn = sum(full); missing = sum(1 for a, b in zip(full, got) if a and not b)
    print(f"{name}: {drawn} pixels lit at full budget, {missing} of them dark at the 1/8 budget")
PY
# The same group over loopback HTTP with 50 ms before every answer (tests/http_test_server.py):
# the index built from the URL into $XDG_CACHE_HOME, then the budget render with it present.
if [ "${HTTP:-1}" = 1 ]; then
  /usr/bin/python3 -u tests/http_test_server.py "$WORK" --latency-ms 50 > "$WORK/server.out" 2>/dev/null &
  server=$!
  trap 'kill $server 2>/dev/null || true' EXIT
  for _ in $(seq 50); do grep -q port "$WORK/server.out" 2>/dev/null && break; sleep 0.1; done
  URL="http://127.0.0.1:$(sed -n 's/.*port \([0-9]*\).*/\1/p' "$WORK/server.out" | head -1)/heart.zarr"
  export XDG_CACHE_HOME=$WORK/xdg
  rm -rf "$XDG_CACHE_HOME"; mkdir -p "$XDG_CACHE_HOME/sparsecast"
  t0=$(date +%s.%N); $BIN index "$URL" >/dev/null; t1=$(date +%s.%N)
  /usr/bin/time -f "%e s %M KiB" -o "$WORK/url.time" $BIN render "$URL" $VIEW --budget $BUDGET --residency sparse \
    -o "$WORK/url.png" 2>/dev/null >/dev/null
  # The first image: the coarse stand-in's frame, since the process started (render --progressive).
  $BIN render "$URL" $VIEW --budget $BUDGET --residency sparse --progressive 1 -o "$WORK/url_progressive.png" \
    --stats "$WORK/url_progressive.json" 2>/dev/null >/dev/null
  first=$(/usr/bin/python3 -c "import json,sys; print(round(json.load(open(sys.argv[1]))['first_frame_since_process_start_ms']))" "$WORK/url_progressive.json")
  echo "URL, 50 ms a request: index built in $(echo "$t1 - $t0" | bc) s; render --budget $BUDGET $(cat "$WORK/url.time") (wall, peak RSS);" \
       "first image (stand-in) ${first} ms after start;" \
       "same bits as the local in-place render: $(cmp -s "$WORK/url.png" "$WORK/heart.zarr.budget.png" && echo yes || echo NO)"
fi
