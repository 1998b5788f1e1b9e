#!/usr/bin/env bash
# Issue 28 item 5: the bench_channels marmoset file (3 channels, out/bench/channels/marmoset3.scv,
# made by tools/bench_channels.sh) as a 512x512 MIP, dense against streamed at a quarter of its
# voxels (--budget 7584K) and at the default budget: frame ms and pages per channel.
# Usage: MODES="dense sparse full dense4" ROUNDS=3 F=... tools/bench_stream_channels.sh 60:255
set -euo pipefail
cd "$(dirname "$0")/.."
F=${F:-out/bench/channels/marmoset3.scv}
OUT=${OUT:-/tmp/bench_stream_channels}; mkdir -p "$OUT"
read -r eye at sampling <<< "$(/usr/bin/python3 tools/peer_camera.py 512x256x79)"
ramp=${1:-60:255}
MODES=${MODES:-dense sparse}
looks="--channel-color 0=1,0,0 --channel-color 1=0,1,0 --channel-color 2=0,0,1 --channel-window 0=$ramp --channel-window 1=$ramp --channel-window 2=$ramp"
for round in $(seq ${ROUNDS:-3}); do
  for mode in $MODES; do
    case $mode in dense) extra="--residency dense";; sparse) extra="--residency sparse --budget 7584K";; full) extra="--residency sparse";; dense4) extra="--residency dense --block 4 --ess chebyshev";; esac
    ./build/sparsecast render $F $looks $extra --blend mip --filter exact --size 512x512 --sampling "$sampling" \
      --eye "$eye" --at "$at" --up 0,-1,0 --fov 30 --frames 5 -o $OUT/$mode.png --stats $OUT/${mode}_$round.json > $OUT/$mode.log 2>&1
    /usr/bin/python3 -c "
import json,sys; j=json.load(open(sys.argv[1]))
ch=j.get('channels')
print(sys.argv[2], sys.argv[3], j['frame_ms_median'], j.get('level'), j.get('bytes_resident'), [c['bricks_resident'] for c in ch] if ch else '', j.get('residency_note','')[:200])" $OUT/${mode}_$round.json $mode $round
  done
done
