#!/usr/bin/env bash
# Issue 28's channel benchmark: MIP of one channel and of three channels, sparsecast against
# VTK 9.1's CPU ray caster (../shared/peers/vtk_render.py --blend mip --channel), interleaved
# rounds, medians. Each volume is made into three channels, converted into one brick file by one
# `convert` of three inputs: the volume itself (red) and either two copies shifted by +-SHIFT
# voxels along x (`shift`: green, blue; numpy.roll; the channels barely overlap, so three channels
# occupy about 3x the positions of one) or two fields derived from it in place (`coloc`: green a
# 3x3x3 maximum, i.e. the structure dilated by a voxel, blue a 3x3x3 mean; co-localised stains,
# as a membrane and a cytoplasm marker of the same cells are) or two intensity maps of it
# (`pointwise`: green 255 (v/255)^2, blue 0.8 v, rounded: the same structures, a contrast-stretched
# and a dimmer stain, whose voxels inside the window are among the volume's own). sparsecast
# draws the brick file with --filter exact (several channels are sampled exactly), one channel
# with --channels 0; VTK gets the same three raw volumes as independent components. Same camera (tools/peer_camera.py: sparsecast's default
# view), same sample distance (0.5 voxel along the central ray), same window.
#   tools/bench_channels.sh            # 512 and 1024, 3 rounds; SIZES, ROUNDS, OUT, ONLY override
# OLD=path/to/another/sparsecast also runs that binary in every round, right after ./build's
# (same files, same options), and prints a second table: old and new frame ms and VTK / each.
# Needs python3-vtk9 and Xvfb (tools/setup.sh --peers): VTK's render window wants a display even
# for its CPU mapper; this script starts its own Xvfb on :78.
set -euo pipefail
cd "$(dirname "$0")/.."
SIZES=${SIZES:-"512 1024"}
ROUNDS=${ROUNDS:-3}
SHIFT=${SHIFT:-12}
OUT=${OUT:-out/bench/channels}
DATA=../shared/data
PEER=../shared/peers/vtk_render.py
mkdir -p "$OUT"
[ -x build/sparsecast ] || bash tools/build.sh
command -v Xvfb > /dev/null || { echo "bench_channels: Xvfb is missing (run tools/setup.sh --peers)" >&2; exit 1; }
/usr/bin/python3 -c "import vtk, numpy" 2> /dev/null ||
  { echo "bench_channels: VTK for /usr/bin/python3 is missing (run tools/setup.sh --peers)" >&2; exit 1; }
Xvfb :78 -screen 0 1280x1024x24 > /dev/null 2>&1 &
XVFB=$!
trap 'kill $XVFB 2> /dev/null || true' EXIT
sleep 1
kill -0 $XVFB 2> /dev/null || { echo "bench_channels: Xvfb did not start on :78 (is it taken?)" >&2; exit 1; }
export DISPLAY=:78
CASES=(
  "marmoset|osv_marmoset_neurons/osv_marmoset_neurons_512x256x79_uint8_from_zfp.raw|512x256x79|60:255|shift"
  "axons|osv_neocortical_layer_1_axons/osv_neocortical_layer_1_axons_732x259x19_uint8_from_zfp.raw|732x259x19|60:255|shift"
  "marmoset-coloc|osv_marmoset_neurons/osv_marmoset_neurons_512x256x79_uint8_from_zfp.raw|512x256x79|60:255|coloc"
  "marmoset-pointwise|osv_marmoset_neurons/osv_marmoset_neurons_512x256x79_uint8_from_zfp.raw|512x256x79|60:255|pointwise"
  "axons-pointwise|osv_neocortical_layer_1_axons/osv_neocortical_layer_1_axons_732x259x19_uint8_from_zfp.raw|732x259x19|60:255|pointwise"
)
if [ -n "${ONLY:-}" ]; then  # ONLY=name1,name2: those cases alone
  kept=()
  for c in "${CASES[@]}"; do [[ ",$ONLY," == *",${c%%|*},"* ]] && kept+=("$c"); done
  [ ${#kept[@]} -gt 0 ] || { echo "bench_channels: ONLY=$ONLY names no case" >&2; exit 2; }
  CASES=("${kept[@]}")
fi
RESULTS=$OUT/results.txt
: > "$RESULTS"
for c in "${CASES[@]}"; do
  IFS='|' read -r name file dims ramp derive <<< "$c"
  raw=$DATA/$file
  [ -f "$raw" ] || { echo "bench_channels: $raw is missing" >&2; exit 1; }
  /usr/bin/python3 - "$raw" "$dims" "$SHIFT" "$OUT/${name}_g_${dims}_uint8.raw" "$OUT/${name}_b_${dims}_uint8.raw" "$derive" <<'PY'
import sys, numpy as np
raw, dims, shift, g, b, derive = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], sys.argv[5], sys.argv[6]
nx, ny, nz = map(int, dims.split('x'))
v = np.fromfile(raw, dtype=np.uint8).reshape(nz, ny, nx)
if derive == "shift":
    np.roll(v, shift, axis=2).tofile(g)
    np.roll(v, -shift, axis=2).tofile(b)
elif derive == "pointwise":  # in float64, rounded: both in 0..255 and never above v
    f = v.astype(np.float64) / 255.0
    np.rint(255.0 * f ** 2).astype(np.uint8).tofile(g)
    np.rint(204.0 * f).astype(np.uint8).tofile(b)
else:  # coloc: separable 3x3x3 maximum and mean, edges clamped (np.pad edge)
    def filt(a, reduce):
        for axis in range(3):
            p = np.pad(a, [(1, 1) if k == axis else (0, 0) for k in range(3)], mode="edge")
            n = a.shape[axis]
            a = reduce([np.take(p, np.arange(o, o + n), axis=axis) for o in range(3)])
        return a
    filt(v, lambda s: np.maximum(np.maximum(s[0], s[1]), s[2])).astype(np.uint8).tofile(g)
    # the mean of 27 uint8 values, rounded: sums stay below 27*255 in int32
    m = filt(v.astype(np.int32), lambda s: s[0] + s[1] + s[2])
    ((m + 13) // 27).astype(np.uint8).tofile(b)
PY
  cp "$raw" "$OUT/${name}_r_${dims}_uint8.raw"
  ./build/sparsecast convert "$OUT/${name}_r_${dims}_uint8.raw" "$OUT/${name}_g_${dims}_uint8.raw" \
    "$OUT/${name}_b_${dims}_uint8.raw" -o "$OUT/${name}3.scv" --force > "$OUT/${name}_convert.log" 2>&1
done
for size in $SIZES; do
  for c in "${CASES[@]}"; do
    IFS='|' read -r name file dims ramp derive <<< "$c"
    lo=${ramp%:*} hi=${ramp#*:}
    read -r eye at sampling <<< "$(/usr/bin/python3 tools/peer_camera.py "$dims")"
    looks="--channel-color 0=1,0,0 --channel-color 1=0,1,0 --channel-color 2=0,0,1"
    looks+=" --channel-window 0=$ramp --channel-window 1=$ramp --channel-window 2=$ramp"
    for round in $(seq "$ROUNDS"); do
      for k in 1 3; do
        shown=$([ $k = 1 ] && echo 0 || echo 0,1,2)
        tag=${name}_${size}_sc$k
        ./build/sparsecast render "$OUT/${name}3.scv" --channels "$shown" $looks --blend mip --filter exact \
          --size "${size}x${size}" --sampling "$sampling" --eye "$eye" --at "$at" --up 0,-1,0 --fov 30 --frames 5 \
          -o "$OUT/$tag.png" --stats "$OUT/$tag.json" > "$OUT/$tag.log" 2>&1 ||
          { echo "bench_channels: sparsecast failed ($OUT/$tag.log)" >&2; exit 1; }
        ms=$(/usr/bin/python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['frame_ms_median'])" "$OUT/$tag.json")
        echo "$size $name sc$k $round $ms" >> "$RESULTS"
        if [ -n "${OLD:-}" ]; then
          tag=${name}_${size}_old$k
          "$OLD" render "$OUT/${name}3.scv" --channels "$shown" $looks --blend mip --filter exact \
            --size "${size}x${size}" --sampling "$sampling" --eye "$eye" --at "$at" --up 0,-1,0 --fov 30 --frames 5 \
            -o "$OUT/$tag.png" --stats "$OUT/$tag.json" > "$OUT/$tag.log" 2>&1 ||
            { echo "bench_channels: $OLD failed ($OUT/$tag.log)" >&2; exit 1; }
          ms=$(/usr/bin/python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['frame_ms_median'])" "$OUT/$tag.json")
          echo "$size $name old$k $round $ms" >> "$RESULTS"
          cmp -s "$OUT/$tag.png" "$OUT/${name}_${size}_sc$k.png" || echo "bench_channels: $tag.png differs from ./build's" >&2
        fi
        extra=()
        [ $k = 3 ] && extra=(--channel "$OUT/${name}_g_${dims}_uint8.raw:0,1,0" --channel "$OUT/${name}_b_${dims}_uint8.raw:0,0,1")
        tag=${name}_${size}_vtk$k
        json=$(/usr/bin/python3 "$PEER" "$OUT/${name}_r_${dims}_uint8.raw" --dims "$dims" --ramp "$ramp" --color 1,0,0 \
                 "${extra[@]}" --blend mip --eye="$eye" --at="$at" --up=0,-1,0 --fov 30 --size "${size}x${size}" \
                 --sd 0.5 --mapper cpu --frames 5 --png "$OUT/$tag.png" 2> "$OUT/$tag.log" | tail -1) ||
          { echo "bench_channels: VTK failed ($OUT/$tag.log)" >&2; exit 1; }
        ms=$(/usr/bin/python3 -c "import json,sys; print(json.loads(sys.argv[1])['frame_ms_median'])" "$json")
        echo "$size $name vtk$k $round $ms" >> "$RESULTS"
      done
    done
    echo "bench_channels: $name at $size done" >&2
  done
done
/usr/bin/python3 - "$RESULTS" "$SIZES" <<'PY'
import collections, statistics, sys
t = collections.defaultdict(list)
names = []
for line in open(sys.argv[1]):
    size, name, who, _, ms = line.split()
    t[(size, name, who)].append(float(ms))
    if name not in names: names.append(name)
print("| size | volume | sparsecast 1 ch ms | sparsecast 3 ch ms | 3 ch / 1 ch | VTK CPU 1 ch ms | VTK CPU 3 ch ms | VTK / sparsecast, 1 ch | VTK / sparsecast, 3 ch |")
print("|---|---|---|---|---|---|---|---|---|")
for size in sys.argv[2].split():
    for n in names:
        m = {w: statistics.median(t[(size, n, w)]) for w in ("sc1", "sc3", "vtk1", "vtk3")}
        print(f"| {size} | {n} | {m['sc1']:.1f} | {m['sc3']:.1f} | {m['sc3'] / m['sc1']:.2f} | {m['vtk1']:.1f} | "
              f"{m['vtk3']:.1f} | {m['vtk1'] / m['sc1']:.2f} | {m['vtk3'] / m['sc3']:.2f} |")
if any(k[2] == "old1" for k in t):
    print("\n| size | volume | channels | old ms | new ms | new / old | VTK / old | VTK / new |")
    print("|---|---|---|---|---|---|---|---|")
    for size in sys.argv[2].split():
        for n in names:
            for k in ("1", "3"):
                o, s, v = (statistics.median(t[(size, n, w + k)]) for w in ("old", "sc", "vtk"))
                print(f"| {size} | {n} | {k} | {o:.2f} | {s:.2f} | {s / o:.3f} | {v / o:.2f} | {v / s:.2f} |")
PY
