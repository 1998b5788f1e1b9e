#!/usr/bin/env bash
# Issue 15's big-file checks, not a test (minutes, ~13 GB of scratch disk under out/bench/formats):
#  1. a tiled BigTIFF larger than 4 GiB written by python3-tifffile (bigtiff=True, 256x256 tiles),
#     converted with peak RSS measured, exported back to raw and compared byte for byte (SHA-256
#     of the pixels as written against SHA-256 of the export);
#  2. a stack of 70,000 small pages (one classic TIFF) converted and exported back equal.
# Prints a Markdown table. DIMS=WxHxD overrides the big volume (default 2048x2048x1100 uint8,
# 4.6 GB); KEEP=1 keeps the files.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=out/bench/formats
mkdir -p "$OUT"
[ -x build/sparsecast ] || bash tools/build.sh
PY=/usr/bin/python3
[ -x "$PY" ] || PY=python3
DIMS=${DIMS:-2048x2048x1100}
IFS=x read -r W H D <<< "$DIMS"

# Writes page by page (bounded memory) and prints the SHA-256 of the pixels in x-fastest order.
write_tiff() {  # path pages height width tile
  "$PY" - "$@" <<'PY'
import hashlib, sys
import numpy as np, tifffile
path, d, h, w, tile = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
sha = hashlib.sha256()
y, x = np.mgrid[0:h, 0:w]
with tifffile.TiffWriter(path, bigtiff=True) as tw:
    for z in range(d):
        # Blobs over a gradient: compressible like microscopy, different on every page.
        page = ((x // 3 + y // 5 + z * 7) % 251).astype(np.uint8)
        page[((x - 700 - z) ** 2 + (y - 900) ** 2) < 300 ** 2] = 255
        tw.write(page, tile=(tile, tile), contiguous=False, metadata=None)
        sha.update(page.tobytes())
print(sha.hexdigest())
PY
}

rss_of() { sed -n 's/.*Maximum resident set size (kbytes): //p' "$1"; }

echo "| check | input | input bytes | convert s | convert peak RSS MiB | export equal |"
echo "|---|---|---|---|---|---|"
big=$OUT/big_tiled_bigtiff.tif
echo "bench_formats: writing $big ($DIMS uint8, 256x256 tiles)" >&2
want=$(write_tiff "$big" "$D" "$H" "$W" 256)
t0=$(date +%s.%N)
/usr/bin/time -v ./build/sparsecast convert "$big" -o "$OUT/big.scv" --force > "$OUT/big_convert.txt" 2> "$OUT/big_time.txt"
t1=$(date +%s.%N)
./build/sparsecast info "$OUT/big.scv" > "$OUT/big_info.txt"
./build/sparsecast export "$OUT/big.scv" -o "$OUT/big_export.raw" --force > /dev/null
got=$(sha256sum "$OUT/big_export.raw" | cut -d' ' -f1)
echo "| tiled BigTIFF > 4 GiB | ${DIMS} uint8, tifffile bigtiff=True, 256x256 tiles | $(stat -c %s "$big") | $(echo "$t1 - $t0" | bc) | $(( $(rss_of "$OUT/big_time.txt") / 1024 )) | $([ "$want" = "$got" ] && echo "yes (sha256 $want)" || echo "NO: wrote $want, exported $got") |"
[ "${KEEP:-0}" = 1 ] || rm -f "$big" "$OUT/big.scv" "$OUT/big_export.raw"

many=$OUT/pages_70000.tif
echo "bench_formats: writing $many (70,000 pages of 16x12)" >&2
"$PY" - "$many" <<'PY' > "$OUT/many_sha.txt"
import hashlib, sys
import numpy as np, tifffile
d = 70000
z = np.arange(d, dtype=np.uint32)[:, None, None]
y, x = np.mgrid[0:12, 0:16]
vol = ((z * 16 * 12 + y * 16 + x) % 65521).astype(np.uint16)  # every page different
tifffile.imwrite(sys.argv[1], vol, metadata=None)  # one page per z slice
print(hashlib.sha256(vol.tobytes()).hexdigest())
PY
want=$(cat "$OUT/many_sha.txt")
t0=$(date +%s.%N)
/usr/bin/time -v ./build/sparsecast convert "$many" -o "$OUT/many.scv" --force > /dev/null 2> "$OUT/many_time.txt"
t1=$(date +%s.%N)
./build/sparsecast export "$OUT/many.scv" -o "$OUT/many_export.raw" --force > /dev/null
got=$(sha256sum "$OUT/many_export.raw" | cut -d' ' -f1)
echo "| 70,000 pages | 16x12x70000 uint16, one classic TIFF | $(stat -c %s "$many") | $(echo "$t1 - $t0" | bc) | $(( $(rss_of "$OUT/many_time.txt") / 1024 )) | $([ "$want" = "$got" ] && echo "yes (sha256 $want)" || echo "NO: wrote $want, exported $got") |"
[ "${KEEP:-0}" = 1 ] || rm -f "$many" "$OUT/many.scv" "$OUT/many_export.raw"
