#!/usr/bin/env bash
# The main job on the embedded default: installs dependencies, builds, makes a synthetic 256^3
# volume and renders it with lavapipe (Chebyshev empty-space skipping, the default) to
# out/quickstart.png, with timings in out/quickstart_stats.json.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
bash tools/build.sh
mkdir -p out
VOLUME=out/shells_256x256x256_uint8.raw
[ -f "$VOLUME" ] || ./build/sparsecast synth --shape shells --dims 256x256x256 --type uint8 -o "$VOLUME"
./build/sparsecast render "$VOLUME" -o out/quickstart.png --size 512x512 --tf ramp:60:255 \
  --device lavapipe --frames 5 --stats out/quickstart_stats.json
echo "quickstart: see out/quickstart.png and out/quickstart_stats.json"
