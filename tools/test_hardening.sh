#!/usr/bin/env bash
# Hardening checks run by CI after the test suite: the unit tests under AddressSanitizer and
# UndefinedBehaviorSanitizer, and the libFuzzer targets for a bounded time each: the .scv reader
# (raw bytes, and structure-aware edits behind valid CRCs), NRRD/TIFF, NIfTI, scene/TF JSON, Zarr arrays, Zarr over HTTP (a fake transport).
#   FUZZ_RUNS (default 60000) inputs per target, from a fixed seed, so that CI is reproducible;
#   FUZZ_SECONDS (default 40) caps each target on a slow machine (a prefix of the same sequence);
#   40 keeps CI within its 30 minutes now that it also builds and tests movies, HTTP and MPI.
set -euo pipefail
cd "$(dirname "$0")/.."
FUZZ_SECONDS=${FUZZ_SECONDS:-40}
FUZZ_RUNS=${FUZZ_RUNS:-60000}

# One sanitized build (clang: ASan + UBSan, with the fuzzers' coverage hooks) for both: the
# libraries are compiled once for the unit tests and the fuzz targets (CI's 30 minutes).
cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DSPARSECAST_FUZZ=ON -DSPARSECAST_BUILD_TESTS=ON >/dev/null
echo "hardening: unit tests with ASan + UBSan"
cmake --build build-fuzz -j 2 --target unit_tests
# Leak checking on: TBB's worker threads are joined at exit, so a leak report is ours.
ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1:suppressions=tools/ubsan.supp \
  ./build-fuzz/tests/unit_tests --gtest_brief=1

echo "hardening: libFuzzer targets, ${FUZZ_RUNS} runs (at most ${FUZZ_SECONDS} s) each"
cmake --build build-fuzz -j 2 --target fuzz_scv_reader fuzz_nrrd_tiff fuzz_nifti_header fuzz_scv_records fuzz_scene_json fuzz_zarr fuzz_zarr_http
rm -rf build-fuzz/corpus-scv build-fuzz/corpus-io build-fuzz/corpus-records build-fuzz/corpus-json build-fuzz/corpus-nifti build-fuzz/corpus-zarr build-fuzz/corpus-zarr-http
mkdir -p build-fuzz/corpus-scv build-fuzz/corpus-io build-fuzz/corpus-records build-fuzz/corpus-json build-fuzz/corpus-nifti build-fuzz/corpus-zarr build-fuzz/corpus-zarr-http
# Seeds: a real brick file and small NRRD/TIFF inputs, so the fuzzers start past the magic.
./build/sparsecast synth -o build-fuzz/seed_9x7x5_uint8.raw --dims 9x7x5 --shape blobs --occupancy 0.3 >/dev/null
./build/sparsecast convert build-fuzz/seed_9x7x5_uint8.raw -o build-fuzz/corpus-scv/seed.scv --force >/dev/null 2>&1
printf 'NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n\n12345678' > build-fuzz/corpus-io/seed.nrrd
[ -f ../shared/data/bian_bead_confocal/Bead_Image1_crop.tif ] && \
  head -c 4096 ../shared/data/bian_bead_confocal/Bead_Image1_crop.tif > build-fuzz/corpus-io/seed.tif
# The TIFF directory walk past classic strips: a tiled BigTIFF and an OME-TIFF with two channels,
# as python3-tifffile writes them (when it is installed; setup.sh installs it).
/usr/bin/python3 - build-fuzz/corpus-io <<'PY' 2>/dev/null || echo "hardening: no tifffile seeds (python3-tifffile missing)"
import sys
import numpy as np, tifffile
d = sys.argv[1]
v = (np.arange(3 * 20 * 24, dtype=np.uint16).reshape(3, 20, 24) * 7)
tifffile.imwrite(d + '/seed_bigtiff_tiled.tif', v, bigtiff=True, tile=(16, 16), metadata=None, photometric='minisblack')
tifffile.imwrite(d + '/seed_ome.ome.tif', v.reshape(3, 1, 20, 24).repeat(2, axis=1), ome=True,
                 metadata={'axes': 'ZCYX', 'PhysicalSizeX': 0.5, 'PhysicalSizeZ': 2.0}, photometric='minisblack')
PY
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_scv_reader -runs="$FUZZ_RUNS" -max_total_time="$FUZZ_SECONDS" -seed=1 \
  -max_len=8192 -rss_limit_mb=2048 build-fuzz/corpus-scv 2>&1 | tail -3
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_nrrd_tiff -runs="$FUZZ_RUNS" -max_total_time="$FUZZ_SECONDS" -seed=1 \
  -max_len=8192 -rss_limit_mb=2048 build-fuzz/corpus-io 2>&1 | tail -3
# NIfTI seeds: a 3x2x2 int16 NIfTI-1 (scaled, sform), its gzip, a 2x2x1x2 float32 NIfTI-2 and a
# big-endian NIfTI-1, written with the standard library only (struct, gzip).
python3 - build-fuzz/corpus-nifti <<'PY'
import gzip, struct, sys
d = sys.argv[1]
def n1(e, dims, dt, bp, data, slope=0.0):
    h = bytearray(352)
    struct.pack_into(e + "i", h, 0, 348); struct.pack_into(e + "8h", h, 40, *dims)
    struct.pack_into(e + "2h", h, 70, dt, bp); struct.pack_into(e + "8f", h, 76, 1, 0.5, 0.75, 2, 1, 1, 1, 1)
    struct.pack_into(e + "3f", h, 108, 352, slope, -1); h[123] = 2; struct.pack_into(e + "2h", h, 252, 1, 2)
    struct.pack_into(e + "12f", h, 280, 0.5, 0, 0, -1, 0, 0.75, 0, 2, 0, 0, 2, 3); h[344:348] = b"n+1\0"
    return bytes(h) + data
a = n1("<", (3, 3, 2, 2, 1, 1, 1, 1), 4, 16, struct.pack("<12h", *range(-6, 6)), 2.0)
open(d + "/seed1.nii", "wb").write(a)
open(d + "/seed1.nii.gz", "wb").write(gzip.compress(a))
open(d + "/seed_be.nii", "wb").write(n1(">", (3, 2, 2, 2, 1, 1, 1, 1), 512, 16, struct.pack(">8H", *range(8))))
h = bytearray(544)
struct.pack_into("<i8s2h8q", h, 0, 540, b"n+2\0\r\n\x1a\n", 16, 32, 4, 2, 2, 1, 2, 1, 1, 1)
struct.pack_into("<8d", h, 104, 1, 1, 1, 1, 1, 1, 1, 1); struct.pack_into("<q", h, 168, 544)
open(d + "/seed2.nii", "wb").write(bytes(h) + struct.pack("<8f", *range(8)))
PY
# 30 s at most (less when FUZZ_SECONDS is less): one header, a small search space.
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_nifti_header -runs="$FUZZ_RUNS" \
  -max_total_time="$((FUZZ_SECONDS < 30 ? FUZZ_SECONDS : 30))" -seed=1 \
  -max_len=8192 -rss_limit_mb=2048 build-fuzz/corpus-nifti 2>&1 | tail -3
# Structure-aware .scv fuzzing: the input is a list of edits to a real brick file's records,
# re-encoded with valid CRCs (the target converts its own seed file at start).
printf '\000\001\002\003\004\005\006\007\010\011\012\013\014\015\016\017\020' > build-fuzz/corpus-records/seed
# The two targets of issue 16 run for the full FUZZ_SECONDS (their runs cap is not the limit).
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_scv_records -runs=$((FUZZ_RUNS * 100)) -max_total_time="$FUZZ_SECONDS" -seed=1 \
  -max_len=512 -rss_limit_mb=2048 build-fuzz/corpus-records 2>&1 | tail -3
# Scene, transfer-function and 2D transfer-function JSON through the real parsers.
cat > build-fuzz/corpus-json/scene.json <<'JSON'
{"volume": {"path": "v_8x8x8_uint8.raw", "spacing": [1, 1, 2]}, "transfer_function": {"points": [[0, 1, 1, 1, 0], [255, 1, 1, 1, 1]]},
 "camera": {"view": "+z", "fov": 30}, "image": {"width": 64, "height": 48}, "quality": {"sampling": 1.5, "ess": "block"},
 "effects": {"shading": true, "gradient_opacity": {"points": [[0, 0], [10, 1]]}, "transfer_2d": {"rows": [{"gradient": 0, "points": [[0, 1, 1, 1, 0]]}]}}}
JSON
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_scene_json -runs=$((FUZZ_RUNS * 100)) -max_total_time="$FUZZ_SECONDS" -seed=1 \
  -max_len=8192 -rss_limit_mb=2048 build-fuzz/corpus-json 2>&1 | tail -3
# Zarr and Zarr over HTTP (a fake transport): seeds written by tests/fuzz/zarr_seeds.py.
/usr/bin/python3 tests/fuzz/zarr_seeds.py build-fuzz/corpus-zarr build-fuzz/corpus-zarr-http
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_zarr -runs=$((FUZZ_RUNS * 100)) \
  -max_total_time=$((FUZZ_SECONDS < 30 ? FUZZ_SECONDS : 30)) -seed=1 \
  -max_len=8192 -rss_limit_mb=2048 build-fuzz/corpus-zarr 2>&1 | tail -3
ASAN_OPTIONS=detect_leaks=1 ./build-fuzz/tests/fuzz/fuzz_zarr_http -runs=$((FUZZ_RUNS * 100)) \
  -max_total_time=$((FUZZ_SECONDS < 30 ? FUZZ_SECONDS : 30)) -seed=1 \
  -max_len=8192 -rss_limit_mb=2048 build-fuzz/corpus-zarr-http 2>&1 | tail -3
echo "hardening: clean"
