#!/usr/bin/env bash
# The distributed-convert benchmark (docs/benchmarks.md, "Distributed convert"): the 4 GiB
# synthetic volume (synth --shape blobs --occupancy 0.3 --dims 2048x2048x1024, made in $DIR and
# removed after unless KEEP=1), from the page cache, converted by: a baseline binary ($BASE, if
# given), this build in one process, -np 2 with the default threads, -np 2 and -np 1 with one
# thread per rank; twice each, interleaved; every output compared with the one-process file.
# Run it under the build lock: flock /tmp/sparsecast-build.lock tools/bench_mpi.sh
set -euo pipefail
cd "$(dirname "$0")/.."
DIR=${DIR:-/tmp/sparsecast-bench-mpi}
B=$PWD/build/sparsecast
M=$PWD/tools/mpirun.sh
mkdir -p "$DIR"
RAW=$DIR/blobs_2048x2048x1024_uint8.raw
export SOURCE_DATE_EPOCH=1
[ -f "$RAW" ] || "$B" synth --shape blobs --occupancy 0.3 --dims 2048x2048x1024 --type uint8 -o "$RAW" >/dev/null
cat "$RAW" > /dev/null
t() { local s; s=$(date +%s.%N); "$@" > "$DIR/last.out" 2>/dev/null; echo "$(date +%s.%N) - $s" | bc; }
for rep in 1 2; do
  [ -n "${BASE:-}" ] && echo "rep $rep baseline one process: $(t "$BASE" convert "$RAW" -o "$DIR/base.scv" --force) s"
  echo "rep $rep one process: $(t "$B" convert "$RAW" -o "$DIR/one.scv" --force) s"
  echo "rep $rep -np 2, default threads: $(t "$M" -np 2 "$B" convert "$RAW" -o "$DIR/np2.scv" --force) s"
  echo "rep $rep -np 2 --threads 1: $(t "$M" -np 2 "$B" convert "$RAW" -o "$DIR/np2t1.scv" --force --threads 1 --stats) s"
  grep '^rank' "$DIR/last.out"
  echo "rep $rep -np 1 --threads 1: $(t "$M" -np 1 "$B" convert "$RAW" -o "$DIR/np1t1.scv" --force --threads 1) s"
done
for f in np2 np2t1 np1t1; do cmp "$DIR/one.scv" "$DIR/$f.scv"; done
echo "every output is the one-process file"
[ "${KEEP:-0}" = 1 ] || rm -rf "$DIR"
