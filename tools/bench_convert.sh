#!/usr/bin/env bash
# Converter benchmark: a >= 4 GiB synthetic volume made by `synth` (streamed) and the shared raw
# volumes, each converted with `sparsecast convert`, side by side with `zstd -T0 -3` on the same
# raw file in the same run (the physical reference). Input MB/s, peak RSS, compression ratio.
# Not a test. Prints a Markdown table; tools/bench_convert.sh > out/bench/convert.md
# The big volume is measured PAIRS times (default 5), convert and zstd alternating (which goes
# first alternates too), one row each: this VM's run-to-run noise is 10-20 %, so one pair alone
# does not settle a comparison.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=out/bench
mkdir -p "$OUT"
[ -x build/sparsecast ] || bash tools/build.sh
# BIG_VOLUME=FILE measures another big raw file instead; SHARED=0 leaves the shared volumes out.
DEFAULT_BIG=$OUT/blobs_2048x2048x1024_uint8.raw
BIG=${BIG_VOLUME:-$DEFAULT_BIG}
if [ "$BIG" = "$DEFAULT_BIG" ] && [ ! -f "$BIG" ]; then
  ./build/sparsecast synth --shape blobs --occupancy 0.3 --dims 2048x2048x1024 --type uint8 -o "$BIG" >&2
fi
FILES=("$BIG")
if [ "${SHARED:-1}" != 0 ]; then for f in ../shared/data/*/*.raw; do FILES+=("$f"); done; fi
echo "| input | size MiB | convert s | convert MB/s | peak RSS MiB | ratio (raw / .scv) | zstd -T0 -3 s | zstd MB/s | zstd ratio |"
echo "|---|---|---|---|---|---|---|---|---|"
RUNS=()
for _ in $(seq "${PAIRS:-5}"); do RUNS+=("$BIG"); done
: > "$OUT/pairs.txt"
run_convert() {
  t0=$(date +%s.%N)
  line=$(/usr/bin/time -f "RSS %M" ./build/sparsecast convert "$f" -o "$OUT/bench.scv" --force 2>&1 >/dev/null | grep RSS || true)
  t1=$(date +%s.%N)
  rss_kib=${line#RSS }
  scv=$(stat -c %s "$OUT/bench.scv")
}
run_zstd() {
  t2=$(date +%s.%N)
  zstd -T0 -3 -q -f "$f" -o "$OUT/bench.zst"
  t3=$(date +%s.%N)
  zst=$(stat -c %s "$OUT/bench.zst")
}
pair=0
for f in "${RUNS[@]}" "${FILES[@]:1}"; do
  bytes=$(stat -c %s "$f")
  cat "$f" > /dev/null  # both tools read from the page cache
  # Which tool goes first alternates from pair to pair, so that neither always runs in the
  # other's wake (its output's writeback, a warmer cache).
  if [ $((pair % 2)) = 0 ]; then run_convert; run_zstd; else run_zstd; run_convert; fi
  pair=$((pair + 1))
  python3 - "$f" "$bytes" "$t0" "$t1" "$rss_kib" "$scv" "$t2" "$t3" "$zst" "$BIG" "$OUT/pairs.txt" <<'PY'
import sys, os
f, b, t0, t1, rss, scv, t2, t3, zst, big, pairs = sys.argv[1:]
b = int(b); c = float(t1) - float(t0); z = float(t3) - float(t2)
print(f"| {os.path.basename(f)} | {b/2**20:.0f} | {c:.2f} | {b/1e6/c:.0f} | {int(rss)/1024:.0f} | {b/int(scv):.2f} | {z:.2f} | {b/1e6/z:.0f} | {b/int(zst):.2f} |")
if f == big:
    open(pairs, "a").write(f"{c} {z}\n")
PY
done
# The issue's line: convert's throughput against zstd's on the 4 GiB volume, pair by pair.
python3 - "$OUT/pairs.txt" <<'PY'
import sys, statistics
r = [float(z) / float(c) for c, z in (l.split() for l in open(sys.argv[1]))]
print(f"\n{len(r)} pairs on the 4 GiB volume, zstd s / convert s: " + ", ".join(f"{x:.2f}" for x in r) +
      f"; median {statistics.median(r):.2f}, {sum(x >= 1 for x in r)} of {len(r)} at least 1")
PY
rm -f "$OUT/bench.scv" "$OUT/bench.zst" "$OUT/pairs.txt"
