#!/usr/bin/env bash
# Hardening checks run by CI after the test suite: the unit tests under AddressSanitizer and
# UndefinedBehaviorSanitizer, and the libFuzzer targets for a bounded time each.
#   FUZZ_RUNS (default 60000) inputs per target, from a fixed seed, so that CI is reproducible;
#   FUZZ_SECONDS (default 60) caps each target on a slow machine (a prefix of the same sequence).
set -euo pipefail
cd "$(dirname "$0")/.."
FUZZ_SECONDS=${FUZZ_SECONDS:-60}
FUZZ_RUNS=${FUZZ_RUNS:-60000}

echo "hardening: unit tests with ASan + UBSan"
cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DSPARSECAST_SANITIZE=ON >/dev/null
cmake --build build-asan -j 2 --target unit_tests
# Leak checking on: TBB's worker threads are joined at exit, so a leak report is ours.
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
  ./build-asan/tests/unit_tests --gtest_brief=1

echo "hardening: libFuzzer targets, ${FUZZ_RUNS} runs (at most ${FUZZ_SECONDS} s) each"
cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DSPARSECAST_FUZZ=ON -DSPARSECAST_BUILD_TESTS=OFF >/dev/null
cmake --build build-fuzz -j 2
rm -rf build-fuzz/corpus-scv build-fuzz/corpus-io
mkdir -p build-fuzz/corpus-scv build-fuzz/corpus-io
# Seeds: a real brick file and small NRRD/TIFF inputs, so the fuzzers start past the magic.
./build/sparsecast synth -o build-fuzz/seed_9x7x5_uint8.raw --dims 9x7x5 --shape blobs --occupancy 0.3 >/dev/null
./build/sparsecast convert build-fuzz/seed_9x7x5_uint8.raw -o build-fuzz/corpus-scv/seed.scv --force >/dev/null 2>&1
printf 'NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n12345678' > build-fuzz/corpus-io/seed.nrrd
[ -f ../shared/data/bian_bead_confocal/Bead_Image1_crop.tif ] && \
  head -c 4096 ../shared/data/bian_bead_confocal/Bead_Image1_crop.tif > build-fuzz/corpus-io/seed.tif
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_scv_reader -runs="$FUZZ_RUNS" -max_total_time="$FUZZ_SECONDS" -seed=1 \
  -max_len=8192 -rss_limit_mb=2048 build-fuzz/corpus-scv 2>&1 | tail -3
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_nrrd_tiff -runs="$FUZZ_RUNS" -max_total_time="$FUZZ_SECONDS" -seed=1 \
  -max_len=8192 -rss_limit_mb=2048 build-fuzz/corpus-io 2>&1 | tail -3
echo "hardening: clean"
