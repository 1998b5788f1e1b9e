#!/usr/bin/env bash
# OME-Zarr export benchmark (docs/benchmarks.md, "OME-Zarr export (issue 15)"): a synthetic
# volume converted to .scv and exported as OME-Zarr 0.4 (Zarr v2, default blosc clevel 2 = zstd 3,
# shuffle) and 0.5 (Zarr v3, sharded, zstd 3), interleaved, RUNS times each (default 3), medians;
# then v2 with blosc --clevel 3 (zstd 5) and with --compressor zstd. Throughput is
# level-0 voxel bytes / wall seconds for all three, so export's rate is comparable to convert's
# (export also writes the coarser levels, 1/7 more voxels). Peak RSS from /usr/bin/time -v.
#   tools/bench_zarr_export.sh              # heart 1024^3 uint8 (1 GiB)
#   DIMS=2048x2048x1024 RUNS=1 tools/bench_zarr_export.sh   # the 4 GiB volume, once
# Not a test. Prints a Markdown table. WORK (default /tmp/zw) holds the files; removed at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
EXE=${EXE:-./build/sparsecast}
WORK=${WORK:-/tmp/zw}
DIMS=${DIMS:-1024x1024x1024}
SHAPE=${SHAPE:-heart}
RUNS=${RUNS:-3}
mkdir -p "$WORK"
RAW=$WORK/v_${DIMS}_uint8.raw  # convert takes dims and type from the name
trap 'rm -rf "$RAW" "$WORK"/v.scv "$WORK"/v2.zarr "$WORK"/v3.zarr "$WORK"/time.txt' EXIT
"$EXE" synth --shape "$SHAPE" --dims "$DIMS" --type uint8 -o "$RAW" >&2
bytes=$(stat -c %s "$RAW")
cat "$RAW" > /dev/null  # convert reads from the page cache

# run NAME COMMAND...: appends "NAME seconds rss_kib out_bytes" to $WORK/results.txt
run() {
  local name=$1 out=$2
  shift 2
  sync
  local t0 t1
  t0=$(date +%s.%N)
  /usr/bin/time -v -o "$WORK/time.txt" "$@" >/dev/null 2>&1
  t1=$(date +%s.%N)
  local rss
  rss=$(awk '/Maximum resident set size/ {print $6}' "$WORK/time.txt")
  # CPU seconds (user + system): steadier than wall time on a VM shared with other work.
  local cpu
  cpu=$(awk '/User time|System time/ {s += $NF} END {print s}' "$WORK/time.txt")
  local size
  size=$(du -sb "$out" | cut -f1)
  echo "$name $(echo "$t1 - $t0" | bc) $rss $size $cpu" >> "$WORK/results.txt"
}
: > "$WORK/results.txt"
for i in $(seq "$RUNS"); do
  run convert "$WORK/v.scv" "$EXE" convert "$RAW" -o "$WORK/v.scv" --force
  # Alternate the two exports' order, so that neither always runs in the other's writeback.
  if [ $((i % 2)) = 1 ]; then
    run export-v2 "$WORK/v2.zarr" "$EXE" export "$WORK/v.scv" -o "$WORK/v2.zarr" --force
    run export-v3 "$WORK/v3.zarr" "$EXE" export "$WORK/v.scv" -o "$WORK/v3.zarr" --zarr-version 3 --force
  else
    run export-v3 "$WORK/v3.zarr" "$EXE" export "$WORK/v.scv" -o "$WORK/v3.zarr" --zarr-version 3 --force
    run export-v2 "$WORK/v2.zarr" "$EXE" export "$WORK/v.scv" -o "$WORK/v2.zarr" --force
  fi
  rm -rf "$WORK/v2.zarr" "$WORK/v3.zarr"
  # blosc's clevel is not zstd's level: c-blosc runs zstd at level 2 clevel - 1, so the default
  # clevel 2 is zstd 3, the level of the .scv bricks; clevel 3 (zstd 5) for comparison. And plain
  # zstd in v2.
  run export-v2-clevel3 "$WORK/v2.zarr" "$EXE" export "$WORK/v.scv" -o "$WORK/v2.zarr" --clevel 3 --force
  rm -rf "$WORK/v2.zarr"
  run export-v2-zstd "$WORK/v2.zarr" "$EXE" export "$WORK/v.scv" -o "$WORK/v2.zarr" --compressor zstd --force
  rm -rf "$WORK/v2.zarr"
done
python3 - "$WORK/results.txt" "$bytes" "$SHAPE $DIMS uint8" <<'PY'
import sys, statistics
path, b, what = sys.argv[1], int(sys.argv[2]), sys.argv[3]
rows = {}
for line in open(path):
    name, s, rss, size, cpu = line.split()
    rows.setdefault(name, []).append((float(s), int(rss), int(size), float(cpu)))
conv = statistics.median(r[0] for r in rows["convert"])
conv_cpu = statistics.median(r[3] for r in rows["convert"])
print(f"{what}, {b / 2**20:.0f} MiB, median of {len(rows['convert'])}")
print("| step | seconds (median) | runs | MB/s (level-0 bytes) | speed vs convert | CPU s (median) | CPU vs convert | peak RSS MiB | output MiB |")
print("|---|---|---|---|---|---|---|---|---|")
for name in ("convert", "export-v2", "export-v3", "export-v2-clevel3", "export-v2-zstd"):
    r = rows[name]
    s = statistics.median(x[0] for x in r)
    c = statistics.median(x[3] for x in r)
    print(f"| {name} | {s:.2f} | {' '.join(f'{x[0]:.2f}' for x in r)} | {b / 1e6 / s:.0f} | {conv / s:.2f}x | "
          f"{c:.2f} | {conv_cpu / c:.2f}x | {max(x[1] for x in r) / 1024:.0f} | {r[-1][2] / 2**20:.1f} |")
PY
