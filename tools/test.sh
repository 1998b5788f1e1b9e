#!/usr/bin/env bash
# Installs what is missing, builds, and runs the test suite (labels unit, gpu, cli, and python:
# the pytest suite of the Python module, python/tests) with ctest.
# Long benchmarks are never part of it. Extra arguments go to ctest (e.g. -L gpu).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
bash tools/build.sh
cd "${BUILD_DIR:-build}"
ctest --output-on-failure -j 2 -L 'unit|gpu|cli|python' "$@"
