#!/usr/bin/env bash
# The viewer's soak (issue 13; not a CI test): under Xvfb, SECONDS of replayed random interaction
# (drags with every button, wheel steps, opacity points moved, resets; seeded) on a brick file,
# then RSS over time from the frames log: the reference is the RSS at the end of the warm-up
# (the first WARMUP seconds), and the report gives the extremes after it as a percentage of it.
#   tools/soak_view.sh [SECONDS=600] [VOLUME=out/bench/view/beetle.scv] [WARMUP=60] [extra view options...]
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_TOTAL=${1:-600}
VOLUME=${2:-out/bench/view/beetle.scv}
WARMUP=${3:-60}
shift $(( $# < 3 ? $# : 3 ))
OUT=out/bench/view
mkdir -p "$OUT"
[ -x build/sparsecast ] || bash tools/build.sh
if [ ! -f "$VOLUME" ] && [ "$VOLUME" = out/bench/view/beetle.scv ]; then
  ./build/sparsecast convert ../shared/data/osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw \
    -o "$VOLUME" --pyramid max >&2
fi
DISPLAY_NO=${BENCH_DISPLAY:-73}
Xvfb :$DISPLAY_NO -screen 0 1280x1024x24 -nolisten tcp >/dev/null 2>&1 &
XVFB=$!
trap 'kill $XVFB 2>/dev/null || true' EXIT
for i in $(seq 50); do [ -e /tmp/.X11-unix/X$DISPLAY_NO ] && break; sleep 0.1; done
echo "[{\"random\": {\"seconds\": $SECONDS_TOTAL, \"seed\": 13}}]" > "$OUT/soak.json"
DISPLAY=:$DISPLAY_NO SPARSECAST_VALIDATION=${SPARSECAST_VALIDATION:-0} ./build/sparsecast view "$VOLUME" \
  --window 1024x768 --replay "$OUT/soak.json" --frames-log "$OUT/soak.jsonl" --exit-after "$((SECONDS_TOTAL + 5))" \
  --tf ramp:172:3614 "$@" > "$OUT/soak.out" 2> "$OUT/soak.err"
echo "exit status 0; $(grep -c 'validation error' "$OUT/soak.err" || true) validation errors"
python3 - "$OUT/soak.jsonl" "$WARMUP" <<'PY'
import json, sys
frames = [json.loads(l) for l in open(sys.argv[1]) if '"frame"' in l]
warm = float(sys.argv[2])
ref = [f for f in frames if f["t"] <= warm][-1]["rss_bytes"]
after = [f["rss_bytes"] for f in frames if f["t"] > warm]
last = frames[-1]
print(f"{len(frames)} frames in {last['t']:.0f} s; RSS at {warm:.0f} s {ref/2**20:.1f} MiB; after it "
      f"min {min(after)/2**20:.1f} MiB ({100*(min(after)/ref-1):+.1f} %), max {max(after)/2**20:.1f} MiB "
      f"({100*(max(after)/ref-1):+.1f} %), last {last['rss_bytes']/2**20:.1f} MiB ({100*(last['rss_bytes']/ref-1):+.1f} %)")
PY
