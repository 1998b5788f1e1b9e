#!/usr/bin/env bash
# The viewer's interaction benchmark (issue 13; not a CI test): under Xvfb, a replayed orbit in a
# 1024x768 window on the shared stag beetle, on the pig-heart-class brick file (budget below
# its dense size) and (issue 28) on a brick file of three channels: the shared marmoset neurons
# and two copies shifted by +-12 voxels along x, as tools/bench_channels.sh makes them, drawn as
# a MIP in red, green and blue with windows 60:255 (and channel 0 alone, --channels 0). Prints, per volume: the first image's time since the process started, frames
# per second delivered during the orbit (frames presented / seconds, and the median frame
# interval), and the seconds from the camera stopping to the refined frame. Frame logs stay in
# out/bench/view/.
#   tools/bench_view.sh [ROUNDS]      (needs tools/setup.sh; the heart: tools/bench_pigheart.sh first)
# SPARSECAST_EXE=PATH runs another build (an A/B against an older binary); TAG=name prefixes the
# run names; ONLY=beetle|heart|channels runs one volume.
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${1:-3}
OUT=out/bench/view
mkdir -p "$OUT"
EXE=${SPARSECAST_EXE:-./build/sparsecast}
TAG=${TAG:-}
[ -x "$EXE" ] || bash tools/build.sh
BEETLE_RAW=../shared/data/osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw
BEETLE=$OUT/beetle.scv
[ -f "$BEETLE" ] || "$EXE" convert "$BEETLE_RAW" -o "$BEETLE" --pyramid max >&2
HEART=out/bench/pigheart/heart.scv
ONLY=${ONLY:-}
MARMOSET_RAW=../shared/data/osv_marmoset_neurons/osv_marmoset_neurons_512x256x79_uint8_from_zfp.raw
MARMOSET3=$OUT/marmoset3.scv
if [ ! -f "$MARMOSET3" ] && [ -f "$MARMOSET_RAW" ] && { [ -z "$ONLY" ] || [ "$ONLY" = channels ]; }; then
  /usr/bin/python3 - "$MARMOSET_RAW" "$OUT" <<'PY'
import sys, numpy as np
v = np.fromfile(sys.argv[1], dtype=np.uint8).reshape(79, 256, 512)
v.tofile(f"{sys.argv[2]}/m_r_512x256x79_uint8.raw")
np.roll(v, 12, axis=2).tofile(f"{sys.argv[2]}/m_g_512x256x79_uint8.raw")
np.roll(v, -12, axis=2).tofile(f"{sys.argv[2]}/m_b_512x256x79_uint8.raw")
PY
  "$EXE" convert "$OUT"/m_{r,g,b}_512x256x79_uint8.raw -o "$MARMOSET3" --force >&2
fi
LOOKS="--channel-color 0=1,0,0 --channel-color 1=0,1,0 --channel-color 2=0,0,1"
LOOKS+=" --channel-window 0=60:255 --channel-window 1=60:255 --channel-window 2=60:255"
DISPLAY_NO=${BENCH_DISPLAY:-71}
Xvfb :$DISPLAY_NO -screen 0 1280x1024x24 -nolisten tcp >/dev/null 2>&1 &
XVFB=$!
trap 'kill $XVFB 2>/dev/null || true' EXIT
for i in $(seq 50); do [ -e /tmp/.X11-unix/X$DISPLAY_NO ] && break; sleep 0.1; done
cat > "$OUT/orbit.json" <<'JSON'
{"events": [
  {"type": "wait_refined", "timeout": 300}, {"after": 0.5, "type": "mark", "name": "orbit_start"},
  {"type": "drag", "from": [300, 400], "to": [900, 420], "duration": 8},
  {"type": "mark", "name": "orbit_end"},
  {"type": "wait_refined", "timeout": 300}, {"type": "mark", "name": "refined"},
  {"type": "screenshot", "path": "SHOT.png"}, {"type": "save_scene", "path": "SHOT.json"},
  {"after": 0.5, "type": "close"}]}
JSON
run() {  # run NAME VOLUME ARGS...
  local name=$1 volume=$2; shift 2
  sed "s|SHOT|$OUT/$name|g" "$OUT/orbit.json" > "$OUT/$name.replay.json"
  DISPLAY=:$DISPLAY_NO "$EXE" view "$volume" --window 1024x768 --replay "$OUT/$name.replay.json" \
    --frames-log "$OUT/$name.jsonl" "$@" > "$OUT/$name.out" 2> "$OUT/$name.err"
  # The refined frame against `render --scene` of the scene the viewer saved: the same bytes?
  "$EXE" render --scene "$OUT/$name.json" -o "$OUT/$name.again.png" > /dev/null 2>&1
  if cmp -s "$OUT/$name.png" "$OUT/$name.again.png"; then SAME="identical"; else SAME="DIFFERENT"; fi
  python3 - "$OUT/$name.jsonl" "$name" "$SAME" <<'PY'
import json, statistics, sys
lines = [json.loads(l) for l in open(sys.argv[1])]
marks = {l["mark"]: l["t"] for l in lines if "mark" in l}
frames = [l for l in lines if "frame" in l]
orbit = [f for f in frames if marks["orbit_start"] < f["t"] <= marks["orbit_end"]]
secs = marks["orbit_end"] - marks["orbit_start"]
first = frames[0]["since_process_start_ms"]
print(f"{sys.argv[2]}: first image {first/1e3:.2f} s after start; orbit {len(orbit)} frames in {secs:.2f} s = "
      f"{len(orbit)/secs:.1f} fps (median interval {statistics.median(f['frame_ms'] for f in orbit):.1f} ms, "
      f"scales {sorted(set(f['scale'] for f in orbit))}); refined {marks['refined'] - marks['orbit_end']:.2f} s after the stop; "
      f"render --scene of the saved scene: {sys.argv[3]}")
PY
}
for r in $(seq "$ROUNDS"); do
  if [ -z "$ONLY" ] || [ "$ONLY" = beetle ]; then
    run ${TAG}beetle_$r "$BEETLE" --tf ramp:172:3614
    run ${TAG}beetle_shaded_$r "$BEETLE" --tf ramp:172:3614 --shading on
  fi
  if [ -f "$HEART" ] && { [ -z "$ONLY" ] || [ "$ONLY" = heart ]; }; then run ${TAG}heart_$r "$HEART" --tf ramp:89:255 --budget 4G; fi
  # shellcheck disable=SC2086
  if [ -f "$MARMOSET3" ] && { [ -z "$ONLY" ] || [ "$ONLY" = channels ]; }; then
    run ${TAG}marmoset3_$r "$MARMOSET3" $LOOKS
    run ${TAG}marmoset1_$r "$MARMOSET3" $LOOKS --channels 0  # the same file, one channel drawn
  fi
done
