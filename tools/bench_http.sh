#!/usr/bin/env bash
# Zarr over HTTP (issue 29 item 3): `render` of a Zarr v2 array of 512^3 uint16 (256 MiB, chunks of
# 64^3, blosc zstd), written in a temporary folder by /usr/bin/python3 with python3-zarr (deleted
# after), from the local path, over loopback from `python3 -m http.server`, and from
# tests/http_test_server.py adding 50 ms per request (and, last, 5 % 503s and 2 % dropped
# connections on top). Wall time and peak RSS by /usr/bin/time; one run each, the files in the
# page cache (a local render first).
# Run under the build lock: flock /tmp/sparsecast-build.lock tools/bench_http.sh
set -euo pipefail
cd "$(dirname "$0")/.."
EXE=${EXE:-build/sparsecast}
DIR=$(mktemp -d /tmp/sparsecast-bench-http.XXXXXX)
PIDS=()
cleanup() { for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done; rm -rf "$DIR"; }
trap cleanup EXIT
/usr/bin/python3 - "$DIR" <<'PY'
import sys, numpy as np, zarr
from numcodecs import Blosc
n = 512
z = zarr.open(sys.argv[1] + "/vol.zarr", mode="w", shape=(n, n, n), chunks=(64, 64, 64), dtype=np.uint16,
              compressor=Blosc(cname="zstd", clevel=1, shuffle=Blosc.BITSHUFFLE))
x = np.arange(n, dtype=np.float32)
for k in range(0, n, 64):
    zz = x[k:k + 64, None, None]
    # Smooth shells with noise: compresses as microscopy does (about 2-3x), not as zeros do.
    r = np.sqrt((zz - n / 2) ** 2 + (x[None, :, None] - n / 2) ** 2 + (x[None, None, :] - n / 2) ** 2)
    v = 20000 + 15000 * np.sin(r / 9) + np.random.default_rng(k).normal(0, 300, r.shape)
    z[k:k + 64] = np.clip(v, 0, 65535).astype(np.uint16)
PY
echo "data: $(du -sm "$DIR/vol.zarr" | cut -f1) MiB on disk, $(ls "$DIR/vol.zarr" | wc -l) files"
serve() {  # serve NAME COMMAND...: starts a server, sets PORT
  local name=$1
  shift
  "$@" > "$DIR/$name.port" 2>/dev/null &
  PIDS+=($!)
  for _ in $(seq 50); do grep -q "port" "$DIR/$name.port" 2>/dev/null && break; sleep 0.1; done
  PORT=$(grep -o 'port [0-9]*' "$DIR/$name.port" | head -1 | cut -d' ' -f2)
}
run() {  # run LABEL INPUT
  /usr/bin/time -f "%e %M" -o "$DIR/time" "$EXE" render "$2" -o "$DIR/$1.png" --size 256x256 >/dev/null 2>&1
  read -r wall rss < "$DIR/time"
  printf '| %-34s | %6.2f s | %5d MiB |\n' "$1" "$wall" "$((rss / 1024))"
}
serve plain /usr/bin/python3 -u -m http.server --bind 127.0.0.1 --directory "$DIR" 0
PLAIN=$PORT
serve slow /usr/bin/python3 -u tests/http_test_server.py "$DIR" --latency-ms 50
SLOW=$PORT
serve flaky /usr/bin/python3 -u tests/http_test_server.py "$DIR" --latency-ms 50 --fail 0.05 --drop 0.02
FLAKY=$PORT
"$EXE" render "$DIR/vol.zarr" -o "$DIR/warm.png" --size 256x256 >/dev/null 2>&1  # files in the page cache
echo "| input | wall | peak RSS |"
echo "|---|---|---|"
run "local path" "$DIR/vol.zarr"
run "python3 -m http.server" "http://127.0.0.1:$PLAIN/vol.zarr"
run "50 ms per request" "http://127.0.0.1:$SLOW/vol.zarr"
run "50 ms, 5 % 503, 2 % dropped" "http://127.0.0.1:$FLAKY/vol.zarr"
cmp "$DIR/local path.png" "$DIR/python3 -m http.server.png" && cmp "$DIR/local path.png" "$DIR/50 ms per request.png" &&
  cmp "$DIR/local path.png" "$DIR/50 ms, 5 % 503, 2 % dropped.png" && echo "images: identical bits"
