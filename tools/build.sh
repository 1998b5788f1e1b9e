#!/usr/bin/env bash
# Configures and builds sparsecast into ./build (Ninja, RelWithDebInfo). Extra arguments go to
# CMake, e.g. tools/build.sh -DSPARSECAST_SANITIZE=ON. BUILD_DIR overrides the folder.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo "$@" >/dev/null
# Two cores, and the GPU-free CI machine has 24 GiB: two compile jobs are the right number.
cmake --build "$BUILD_DIR" -j "${JOBS:-2}"
