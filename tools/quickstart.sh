#!/usr/bin/env bash
# The main job on the embedded default: installs dependencies, builds, converts the shared stag
# beetle (CT, 416x208x124 uint16) into a brick file and renders it in colour with shading from
# sparse residency on lavapipe (Chebyshev empty-space skipping, the default for streamed brick files) to
# out/quickstart.png, with timings in out/quickstart_stats.json. The scene (table, camera,
# lights) is docs/examples/beetle.json; `sparsecast view out/beetle.scv --scene
# docs/examples/beetle.json` opens it in the viewer.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
bash tools/build.sh
mkdir -p out
RAW=../shared/data/osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw
if [ ! -f "$RAW" ]; then
  echo "quickstart: $RAW is missing (the shared data sits beside this repository as ../shared)" >&2
  exit 1
fi
SCV=out/beetle.scv
[ -f "$SCV" ] || ./build/sparsecast convert "$RAW" -o "$SCV" --pyramid max
./build/sparsecast render "$SCV" --scene docs/examples/beetle.json -o out/quickstart.png \
  --device lavapipe --frames 5 --stats out/quickstart_stats.json
echo "quickstart: see out/quickstart.png and out/quickstart_stats.json"
echo "quickstart: the viewer: build/sparsecast view $SCV --scene docs/examples/beetle.json (under Xvfb: xvfb-run -s \"-screen 0 1280x1024x24\" ...)"
