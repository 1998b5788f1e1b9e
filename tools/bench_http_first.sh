#!/usr/bin/env bash
# The first and the complete image of an OME-Zarr URL (issue 29 item 3), not in CI: the heart group
# of tools/bench_zarr_inplace.sh (4 levels, 1024^3 uint8 at level 0, 128^3 chunks; written there
# first when $WORK has none) served by tests/http_test_server.py --latency-ms 50 (FLAKY="--fail
# 0.05 --drop 0.02" adds 503s and dropped connections), rendered at a budget of 1/8 of level 0.
# Each of ROUNDS rounds: the local in-place render; the URL with its index present in
# $XDG_CACHE_HOME: `render --progressive 4` (the first image: its first frame, the coarse stand-in,
# first_frame_since_process_start_ms; the process's wall and peak RSS), `render` (the complete
# still), `stream --frames 1` (its first frame since the process started), `render --progressive 4`
# with the default table (its histogram reads level 2 of the store); and with no index (built
# first, whole): `render --progressive 4` at the default connections (6, growing to 32 over kept-alive
# connections) and at 16; and the local render with no index beside (built first: the no-index
# runs' like-for-like baseline). Medians printed.
# Run under the build lock: flock /tmp/sparsecast-build.lock tools/bench_http_first.sh
set -euo pipefail
cd "$(dirname "$0")/.."
SRC=$PWD
BIN=${BIN:-$SRC/build/sparsecast}
WORK=${WORK:-/tmp/sparsecast-bench-zarr-inplace}
ROUNDS=${ROUNDS:-3}
N=${N:-1024}
BUDGET=$((N * N * N / 8))
VIEW="--size 512x512 --device cpu --tf ramp:90:255 --budget $BUDGET --residency sparse"
[ -f "$WORK/heart.zarr/.zattrs" ] || HTTP=0 WORK=$WORK BIN=$BIN tools/bench_zarr_inplace.sh >/dev/null
LOG=$WORK/first.access.log
/usr/bin/python3 -u tests/http_test_server.py "$WORK" --latency-ms 50 ${FLAKY:-} --access-log "$LOG" \
  > "$WORK/first.server.out" 2>/dev/null &
server=$!
trap 'kill $server 2>/dev/null || true' EXIT
for _ in $(seq 50); do grep -q port "$WORK/first.server.out" 2>/dev/null && break; sleep 0.1; done
URL="http://127.0.0.1:$(sed -n 's/.*port \([0-9]*\).*/\1/p' "$WORK/first.server.out" | head -1)/heart.zarr"
export XDG_CACHE_HOME=$WORK/first.xdg
R=$WORK/first.results
: > "$R"
timed() {  # timed NAME COMMAND...: "NAME wall_s rss_mib [first_ms]" appended to $R
  local name=$1
  shift
  /usr/bin/time -f "%e %M" -o "$WORK/first.time" "$@" >/dev/null 2>"$WORK/first.err" || { cat "$WORK/first.err"; exit 1; }
  read -r wall rss < "$WORK/first.time"
  local first=""
  [ -f "$WORK/first.json" ] && first=$(/usr/bin/python3 -c \
    "import json,sys; v=json.load(open(sys.argv[1])).get('first_frame_since_process_start_ms'); print('' if v is None else round(v))" "$WORK/first.json")
  rm -f "$WORK/first.json"
  echo "$name $wall $((rss / 1024)) $first" >> "$R"
}
same() { cmp -s "$1" "$WORK/first.local.png" && echo yes || echo NO; }
$BIN render "$WORK/heart.zarr" $VIEW -o "$WORK/first.local.png" >/dev/null 2>&1  # index beside, page cache
for round in $(seq "$ROUNDS"); do
  rm -f "$WORK/heart.zarr/.sparsecast-index.scv"
  timed local_noindex $BIN render "$WORK/heart.zarr" $VIEW -o "$WORK/first.local.png"
  timed local $BIN render "$WORK/heart.zarr" $VIEW -o "$WORK/first.local.png"
  rm -rf "$XDG_CACHE_HOME"; mkdir -p "$XDG_CACHE_HOME/sparsecast"
  timed noindex_6 $BIN render "$URL" $VIEW --progressive 4 -o "$WORK/first.noindex.png" --stats "$WORK/first.json"
  echo "round $round: no index, same bits: $(same "$WORK/first.noindex.png")"
  rm -rf "$XDG_CACHE_HOME"; mkdir -p "$XDG_CACHE_HOME/sparsecast"
  timed noindex_16 $BIN render "$URL" $VIEW --progressive 4 --http-connections 16 -o "$WORK/first.noindex16.png" \
    --stats "$WORK/first.json"
  : > "$LOG"
  timed progressive $BIN render "$URL" $VIEW --progressive 4 -o "$WORK/first.url.png" --stats "$WORK/first.json"
  echo "round $round: index present, progressive: same bits: $(same "$WORK/first.url.png"), $(wc -l < "$LOG") requests"
  timed still $BIN render "$URL" $VIEW -o "$WORK/first.still.png"
  echo "round $round: index present, still: same bits: $(same "$WORK/first.still.png")"
  timed stream $BIN stream "$URL" $VIEW --views 1 --tf-changes 0 --frames 1 --json "$WORK/first.json"
  timed default_table $BIN render "$URL" ${VIEW/--tf ramp:90:255/} --progressive 4 -o "$WORK/first.deftf.png" \
    --stats "$WORK/first.json"
done
/usr/bin/python3 - "$R" "$BUDGET" <<'PY'
import sys, statistics as st
rows = {}
for line in open(sys.argv[1]):
    f = line.split()
    rows.setdefault(f[0], []).append([float(x) for x in f[1:]])
med = lambda k, i: st.median(r[i] for r in rows[k])
local = med("local", 0)
bound = int(sys.argv[2]) / 2**20 + 256
print(f"medians of {len(rows['local'])} rounds (budget {int(sys.argv[2]) >> 20} MiB, + 256 MiB = {bound:.0f} MiB)")
print("| run | first image | wall (x local) | peak RSS |")
print("|---|---|---|---|")
for k in ["local", "local_noindex", "progressive", "still", "stream", "default_table", "noindex_6", "noindex_16"]:
    first = f"{med(k, 2) / 1000:.2f} s" if len(rows[k][0]) > 2 else "-"
    print(f"| {k} | {first} | {med(k, 0):.2f} s ({med(k, 0) / local:.1f}x) | {med(k, 1):.0f} MiB |")
PY
