#!/usr/bin/env bash
# Issue 27's large-page check, not a test (seconds per conversion; ~2.6 GB of sparse scratch
# files under out/bench/big_page): a TIFF whose one page is 1.2 GB of zeros (34640x34640 uint8,
# zlib, 512x512 tiles, a 1.3 MB file written tile by tile with python3-tifffile), the same page
# in 64-row zlib strips, and the same slice as a raw file (sparse, all zeros), each converted with
# `/usr/bin/time -v`: peak RSS and seconds, median of ROUNDS. With a second binary (BASE=path),
# the two run interleaved, A then B then A..., and their outputs are compared byte for byte but
# for the metadata's created time. Prints a Markdown table.
#   tools/bench_big_page.sh                 # build/sparsecast, 3 rounds
#   BASE=/tmp/sc_main ROUNDS=5 tools/bench_big_page.sh
# The issue's line: peak RSS below 256 MiB for the tiled page.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=out/bench/big_page
mkdir -p "$OUT"
[ -x build/sparsecast ] || bash tools/build.sh
PY=/usr/bin/python3
[ -x "$PY" ] || PY=python3
EXES=(build/sparsecast)
[ -n "${BASE:-}" ] && EXES+=("$BASE")
ROUNDS=${ROUNDS:-3}
N=34640

make_tiff() {  # path, tile or strip
  [ -f "$1" ] && return
  echo "bench_big_page: writing $1" >&2
  "$PY" - "$1" "$2" "$N" <<'PY'
import sys
import numpy as np, tifffile
path, layout, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
if layout == "tile":
    tile = np.zeros((512, 512), np.uint8)
    count = ((n + 511) // 512) ** 2
    tiles = (tile for _ in range(count))
    tifffile.imwrite(path, data=tiles, shape=(n, n), dtype=np.uint8, tile=(512, 512), compression="zlib")
else:  # tifffile takes no iterator of strips; np.zeros is calloc'd, its pages never written
    tifffile.imwrite(path, np.zeros((n, n), np.uint8), rowsperstrip=64, compression="zlib")
PY
}
make_tiff "$OUT/tiles.tif" tile
make_tiff "$OUT/strips.tif" strip
[ -f "$OUT/zeros.raw" ] || truncate -s $((N * N)) "$OUT/zeros.raw"

declare -A ARGS=([tiles.tif]="" [strips.tif]="" [zeros.raw]="--dims ${N}x${N}x1 --type uint8")
echo "| input | binary | peak RSS MiB (median) | seconds (median) | rounds | output equal to the first binary's |"
echo "|---|---|---:|---:|---:|---|"
for input in tiles.tif strips.tif zeros.raw; do
  : > "$OUT/runs.txt"
  for round in $(seq "$ROUNDS"); do
    for i in "${!EXES[@]}"; do
      # shellcheck disable=SC2086
      /usr/bin/time -f "%M %e" -o "$OUT/time.txt" "${EXES[$i]}" convert "$OUT/$input" ${ARGS[$input]} \
        -o "$OUT/out$i.scv" --force > /dev/null 2> "$OUT/err.txt" || { cat "$OUT/err.txt" >&2; exit 1; }
      echo "$i $(cat "$OUT/time.txt")" >> "$OUT/runs.txt"
    done
  done
  for i in "${!EXES[@]}"; do
    same=first
    if [ "$i" != 0 ]; then
      same=$("$PY" - "$OUT/out0.scv" "$OUT/out$i.scv" <<'PY'
import re, sys
a, b = (re.sub(rb'"created":"[^"]*"', b'"created":""', open(p, "rb").read()) for p in sys.argv[1:])
print("yes" if a == b else "NO")
PY
)
    fi
    "$PY" - "$OUT/runs.txt" "$i" "$input" "${EXES[$i]}" "$same" <<'PY'
import statistics, sys
runs, i, name, exe, same = sys.argv[1:]
rows = [l.split() for l in open(runs) if l.split()[0] == i]
rss = statistics.median(int(r[1]) for r in rows) / 1024
sec = statistics.median(float(r[2]) for r in rows)
print(f"| {name} | {exe} | {rss:.0f} | {sec:.2f} | {len(rows)} | {same} |")
PY
  done
done
rm -f "$OUT"/out*.scv "$OUT/runs.txt" "$OUT/time.txt" "$OUT/err.txt"
