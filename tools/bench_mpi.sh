#!/usr/bin/env bash
# The distributed-convert benchmark (docs/benchmarks.md, "Distributed convert"): the 4 GiB
# synthetic volume (synth --shape blobs --occupancy 0.3 --dims 2048x2048x1024, made in $DIR and
# removed after unless KEEP=1), from the page cache, converted by: a baseline binary ($BASE, if
# given), this build in one process, -np 2 with the default threads, -np 2 and -np 1 with one
# thread per rank; $ROUNDS rounds (default 3), interleaved, then each run's median; every output
# compared with the first one-process file (cmp, untimed). PHASES=1 also prints the -np 2 --threads 1 runs' phase
# times (SPARSECAST_MPI_PHASES). Each output is removed before its run (untimed): replacing a file
# makes ext4 start the new one's writeback at the rename (auto_da_alloc), about 0.2 s here in
# every variant. SCALING=1 adds what the machine gives two workers: one --threads 1 convert
# without mpirun, alone and two at once (the bound on -np 2 --threads 1's speed-up). Run it under
# the build lock:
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
t() {  # t NAME OUT COMMAND...: runs it (OUT removed first), prints and records its wall time, compares OUT
  local name=$1 out=$2 s e; shift 2
  rm -f "$out"
  s=$(date +%s.%N); "$@" > "$DIR/last.out" 2> "$DIR/last.err"; e=$(date +%s.%N)
  local d; d=$(echo "$e - $s" | bc); times[$name]+="$d "; echo "round $rep $name: $d s"
  [ -f "$DIR/one.keep" ] || cp "$out" "$DIR/one.keep"
  cmp "$DIR/one.keep" "$out"
  rm -f "$out"
}
for rep in $(seq "$ROUNDS"); do
  t "one process" "$DIR/one.scv" "$B" convert "$RAW" -o "$DIR/one.scv"
  [ -n "${BASE:-}" ] && t "baseline one process" "$DIR/base.scv" "$BASE" convert "$RAW" -o "$DIR/base.scv"
  t "-np 2, default threads" "$DIR/np2.scv" "$M" -np 2 "$B" convert "$RAW" -o "$DIR/np2.scv"
  t "-np 2 --threads 1" "$DIR/np2t1.scv" env SPARSECAST_MPI_PHASES=1 "$M" -np 2 "$B" convert "$RAW" -o "$DIR/np2t1.scv" --threads 1 --stats
  grep '^rank' "$DIR/last.out"
  [ "${PHASES:-0}" = 1 ] && grep '^rank' "$DIR/last.err" | sort -s -k2,2n
  t "-np 1 --threads 1" "$DIR/np1t1.scv" "$M" -np 1 "$B" convert "$RAW" -o "$DIR/np1t1.scv" --threads 1
  if [ "${SCALING:-0}" = 1 ]; then
    t "--threads 1 alone" "$DIR/a.scv" "$B" convert "$RAW" -o "$DIR/a.scv" --threads 1
    t "two --threads 1 at once" "$DIR/a.scv" bash -c "'$B' convert '$RAW' -o '$DIR/a.scv' --threads 1 >/dev/null &
      '$B' convert '$RAW' -o '$DIR/b.scv' --threads 1; wait; cmp '$DIR/a.scv' '$DIR/b.scv' && rm '$DIR/b.scv'"
  fi
done
rm -f "$DIR/one.keep"
echo "every output is the one-process file"
for name in "baseline one process" "one process" "-np 2, default threads" "-np 2 --threads 1" "-np 1 --threads 1" \
    "--threads 1 alone" "two --threads 1 at once"; do
  [ -n "${times[$name]:-}" ] || continue
  echo "median $name: $(echo "${times[$name]}" | tr ' ' '\n' | grep . | sort -n | awk '{a[NR]=$1} END {print (NR % 2 ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2)}') s (${times[$name]% })"
done
[ "${KEEP:-0}" = 1 ] || rm -rf "$DIR"
