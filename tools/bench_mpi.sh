#!/usr/bin/env bash
# The distributed-convert benchmark (docs/benchmarks.md, "Distributed convert"): the 4 GiB
# synthetic volume (synth --shape blobs --occupancy 0.3 --dims 2048x2048x1024, made in $DIR and
# removed after unless KEEP=1), from the page cache, converted by: a baseline binary ($BASE, if
# given), this build in one process, -np 2 with the default threads, -np 2 and -np 1 with one
# thread per rank; $ROUNDS rounds (default 3), interleaved, then each run's median; every output
# compared with the one-process file. PHASES=1 also prints the -np 2 --threads 1 runs' phase
# times (SPARSECAST_MPI_PHASES). Run it under the build lock:
#   flock /tmp/sparsecast-build.lock tools/bench_mpi.sh
set -euo pipefail
cd "$(dirname "$0")/.."
DIR=${DIR:-/tmp/sparsecast-bench-mpi}
B=$PWD/build/sparsecast
M=$PWD/tools/mpirun.sh
ROUNDS=${ROUNDS:-3}
mkdir -p "$DIR"
RAW=$DIR/blobs_2048x2048x1024_uint8.raw
export SOURCE_DATE_EPOCH=1
[ -f "$RAW" ] || "$B" synth --shape blobs --occupancy 0.3 --dims 2048x2048x1024 --type uint8 -o "$RAW" >/dev/null
cat "$RAW" > /dev/null
declare -A times
t() {  # t NAME COMMAND...: runs it, prints and records its wall time
  local name=$1 s e; shift
  s=$(date +%s.%N); "$@" > "$DIR/last.out" 2> "$DIR/last.err"; e=$(date +%s.%N)
  local d; d=$(echo "$e - $s" | bc); times[$name]+="$d "; echo "round $rep $name: $d s"
}
for rep in $(seq "$ROUNDS"); do
  [ -n "${BASE:-}" ] && t "baseline one process" "$BASE" convert "$RAW" -o "$DIR/base.scv" --force
  t "one process" "$B" convert "$RAW" -o "$DIR/one.scv" --force
  t "-np 2, default threads" "$M" -np 2 "$B" convert "$RAW" -o "$DIR/np2.scv" --force
  t "-np 2 --threads 1" env SPARSECAST_MPI_PHASES=1 "$M" -np 2 "$B" convert "$RAW" -o "$DIR/np2t1.scv" --force --threads 1 --stats
  grep '^rank' "$DIR/last.out"
  [ "${PHASES:-0}" = 1 ] && grep '^rank' "$DIR/last.err" | sort -s -k2,2n
  t "-np 1 --threads 1" "$M" -np 1 "$B" convert "$RAW" -o "$DIR/np1t1.scv" --force --threads 1
done
for f in np2 np2t1 np1t1; do cmp "$DIR/one.scv" "$DIR/$f.scv"; done
echo "every output is the one-process file"
for name in "baseline one process" "one process" "-np 2, default threads" "-np 2 --threads 1" "-np 1 --threads 1"; do
  [ -n "${times[$name]:-}" ] || continue
  echo "median $name: $(echo "${times[$name]}" | tr ' ' '\n' | grep . | sort -n | awk '{a[NR]=$1} END {print (NR % 2 ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2)}') s (${times[$name]% })"
done
[ "${KEEP:-0}" = 1 ] || rm -rf "$DIR"
