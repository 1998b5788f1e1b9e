#!/usr/bin/env bash
# sparsecast against VTK 9.1's CPU (fixed-point) and GPU ray cast mappers on the same raw volume,
# camera, ramp, image size and sample distance (issue 14; a benchmark, not a CI test). The
# sample distance is 0.5 voxel along the central ray for both: sparsecast's Eqn 2 takes
# n = f max(d) |span / d| samples, so its --sampling f is 2 / (max(d) |v / d|) for the unit view
# direction v (along the longest axis f = 2; along a short one much less). VTK runs
# through ../shared/peers/vtk_render.py under Xvfb (the GPU mapper on llvmpipe). Per case the
# three renderers run in interleaved rounds; medians over the rounds. Prints a Markdown table
# (frame ms, ratios, RMSE between the images) and writes a montage PNG of the images per size.
#   tools/bench_peers.sh [ROUNDS] [SIZES]    (default: 3 rounds, "512 1024"); then the 1- and
#   3-channel MIP against VTK (tools/bench_channels.sh) unless CHANNELS=0
# CASES="mri mri_dense" runs only the named cases; MAPPERS=cpu leaves VTK's GPU mapper out (its
# columns then read "-"); SPARSECAST=path/to/sparsecast times another binary; SPARSECAST_FLAGS="..." adds
# render options (e.g. "--opacity-correction table", a quality mode) to every sparsecast run.
# VARIANTS="exact=--filter exact;table=--filter exact --opacity-correction table" times several
# option sets against the same VTK runs: in each round every variant runs once per case (their
# order reversed every other round), one table each, then their ratios side by side (it replaces
# SPARSECAST_FLAGS; an empty flags part, "default=", runs the defaults).
# Needs python3-vtk9, xvfb, xauth (tools/setup.sh --peers) and /usr/bin/python3 with numpy.
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${1:-3}
SIZES=${2:-512 1024}
OUT=out/bench/peers
PEER=../shared/peers/vtk_render.py
DATA=../shared/data
mkdir -p "$OUT"
CASES_FILTER=${CASES:-}
SPARSECAST=${SPARSECAST:-./build/sparsecast}
MAPPERS=${MAPPERS:-cpu gpu}
[ -x "$SPARSECAST" ] || bash tools/build.sh
for need in Xvfb xauth; do
  command -v "$need" > /dev/null || { echo "bench_peers: $need is missing (run tools/setup.sh --peers)" >&2; exit 1; }
done
/usr/bin/python3 -c "import vtk, numpy" 2> /dev/null ||
  { echo "bench_peers: VTK for /usr/bin/python3 is missing (run tools/setup.sh --peers)" >&2; exit 1; }
DISPLAY_NUM=:77
Xvfb "$DISPLAY_NUM" -screen 0 1280x1024x24 > /dev/null 2>&1 &
XVFB=$!
trap 'kill $XVFB 2> /dev/null || true' EXIT
sleep 1
kill -0 $XVFB 2> /dev/null || { echo "bench_peers: Xvfb did not start on $DISPLAY_NUM (is it taken?)" >&2; exit 1; }
export DISPLAY=$DISPLAY_NUM

# name|raw file|dims|type|ramp|fov (the cases of issue 14's table, then issue 31 item 1's two
# dense ones: the MRI head semi-transparent (ramp 20:1000: opacity 0.13 per voxel at 150, the bright tissue) and nearer (fov 20),
# so that it fills most of the view; the chest CT with a ramp over its soft tissue)
ALL_CASES=(
  "mri|niivue_chris_t1_mri/niivue_chris_t1_mri_188x256x190_uint8.raw|188x256x190|uint8|40:150|30"
  "chest_ct|vtkjs_lidc2_chest_ct/vtkjs_lidc2_chest_ct_256x256x133_uint8.raw|256x256x133|uint8|100:220|30"
  "stag_beetle|osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw|416x208x124|uint16|172:3614|30"
  "kingsnake|osv_kingsnake/osv_kingsnake_256x256x199_uint8_from_zfp.raw|256x256x199|uint8|106:255|30"
  "marmoset|osv_marmoset_neurons/osv_marmoset_neurons_512x256x79_uint8_from_zfp.raw|512x256x79|uint8|60:255|30"
  "mri_dense|niivue_chris_t1_mri/niivue_chris_t1_mri_188x256x190_uint8.raw|188x256x190|uint8|20:1000|20"
  "ct_soft|vtkjs_lidc2_chest_ct/vtkjs_lidc2_chest_ct_256x256x133_uint8.raw|256x256x133|uint8|10:120|30"
)
CASES=()
for c in "${ALL_CASES[@]}"; do
  name=${c%%|*}
  if [ -z "$CASES_FILTER" ] || [[ " $CASES_FILTER " == *" $name "* ]]; then CASES+=("$c"); fi
done
[ ${#CASES[@]} -gt 0 ] || { echo "bench_peers: CASES='$CASES_FILTER' names no case" >&2; exit 1; }
RESULTS=$OUT/results.txt
# label=flags;label=flags... (one unlabelled variant, "sparsecast", without VARIANTS)
IFS=';' read -ra VARS <<< "${VARIANTS:-sparsecast=${SPARSECAST_FLAGS:-}}"
for v in "${VARS[@]}"; do
  [[ "$v" == *=* && -n "${v%%=*}" && "${v%%=*}" =~ ^[A-Za-z0-9_.-]+$ ]] ||
    { echo "bench_peers: VARIANTS entry '$v' is not label=flags (label: letters, digits, _ . -)" >&2; exit 1; }
done
: > "$RESULTS"
for size in $SIZES; do
  for c in "${CASES[@]}"; do
    IFS='|' read -r name file dims type ramp fov <<< "$c"
    raw=$DATA/$file
    [ -f "$raw" ] || { echo "bench_peers: $raw is missing" >&2; exit 1; }
    # sparsecast's default view written out for VTK (tools/peer_camera.py): fov 30 (the dense
    # head: 20, same eye),
    # eye at 1.05 x the bounding sphere's radius / sin(15 deg) along -(0.45, 0.35, 1), up -y.
    cam=$(/usr/bin/python3 tools/peer_camera.py "$dims")
    read -r eye at sampling <<< "$cam"
    for round in $(seq "$ROUNDS"); do
      order=("${VARS[@]}")
      if [ $((round % 2)) = 0 ]; then
        order=(); for ((k = ${#VARS[@]} - 1; k >= 0; --k)); do order+=("${VARS[k]}"); done
      fi
      for v in "${order[@]}"; do
        label=${v%%=*} flags=${v#*=}
        who=sparsecast; [ -n "${VARIANTS:-}" ] && who=sparsecast-$label
        log=$OUT/${name}_${size}_$who.log
        "$SPARSECAST" render "$raw" --dims "$dims" --type "$type" --tf "ramp:$ramp" --size "${size}x${size}" \
          --sampling "$sampling" --eye "$eye" --at "$at" --up 0,-1,0 --fov "$fov" --frames 5 $flags \
          -o "$OUT/${name}_${size}_$who.png" --stats "$OUT/${name}_${size}_$who.json" > "$log" 2>&1 ||
          { echo "bench_peers: sparsecast ($label) failed on $name at $size (see $log)" >&2; exit 1; }
        ms=$(/usr/bin/python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['frame_ms_median'])" \
               "$OUT/${name}_${size}_$who.json")
        echo "$size $name $who $round $ms $sampling" >> "$RESULTS"
      done
      for mapper in $MAPPERS; do
        log=$OUT/${name}_${size}_vtk_$mapper.log
        json=$(/usr/bin/python3 "$PEER" "$raw" --dims "$dims" --type "$type" --ramp "$ramp" --eye="$eye" --at="$at" \
                 --up=0,-1,0 --fov "$fov" --size "${size}x${size}" --sd 0.5 --mapper $mapper --frames 5 \
                 --png "$OUT/${name}_${size}_vtk_$mapper.png" 2> "$log" | tail -1) ||
          { echo "bench_peers: VTK's $mapper mapper failed on $name at $size (see $log)" >&2; exit 1; }
        ms=$(/usr/bin/python3 -c "import json,sys; print(json.loads(sys.argv[1])['frame_ms_median'])" "$json")
        echo "$size $name vtk_$mapper $round $ms" >> "$RESULTS"
      done
    done
    echo "bench_peers: $name at $size done" >&2
  done
done

/usr/bin/python3 - "$OUT" "$RESULTS" "$SIZES" <<'PY'
import collections, statistics, sys, os
import numpy as np
import vtk
from vtk.util import numpy_support
out, results, sizes = sys.argv[1], sys.argv[2], sys.argv[3].split()
def read_png(path):
    r = vtk.vtkPNGReader(); r.SetFileName(path); r.Update()
    img = r.GetOutput(); w, h, _ = img.GetDimensions()
    a = numpy_support.vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3]
    return np.flipud(a).astype(np.float64) / 255.0  # VTK's rows run bottom-up
def write_png(path, a):
    h, w, _ = a.shape
    img = vtk.vtkImageData(); img.SetDimensions(w, h, 1)
    arr = numpy_support.numpy_to_vtk(np.ascontiguousarray(np.flipud(a)).reshape(-1, 3), deep=1)
    img.GetPointData().SetScalars(arr)
    wr = vtk.vtkPNGWriter(); wr.SetFileName(path); wr.SetInputData(img); wr.Write()
t = collections.defaultdict(list)
for line in open(results):
    size, name, who, _, ms = line.split()[:5]
    t[(size, name, who)].append(float(ms))
names, variants = [], []
for line in open(results):
    n, who = line.split()[1:3]
    if n not in names: names.append(n)
    if who.startswith("sparsecast") and who not in variants: variants.append(who)
summary = {}  # (size, variant) -> ratios per case
for size, sc in [(size, sc) for size in sizes for sc in variants]:
    flags = dict(v.split("=", 1) for v in os.environ.get("VARIANTS", "").split(";") if "=" in v)
    label = sc[len("sparsecast-"):]
    print(f"\n### {size}x{size}" + (f", {label}: `{flags.get(label, '').strip() or 'the defaults'}`" if sc != "sparsecast" else "") + "\n")
    print("| volume | sparsecast --sampling | sparsecast ms | VTK CPU ms | VTK GPU (llvmpipe) ms | VTK CPU / sparsecast | VTK GPU / sparsecast | RMSE vs VTK CPU | RMSE vs VTK GPU |")
    print("|---|---|---|---|---|---|---|---|---|")
    ratios = []
    tiles = []
    for n in names:
        s = statistics.median(t[(size, n, sc)]); c = statistics.median(t[(size, n, "vtk_cpu")])
        gpu = bool(t[(size, n, "vtk_gpu")])  # MAPPERS=cpu leaves it out
        g = statistics.median(t[(size, n, "vtk_gpu")]) if gpu else float("nan")
        ims = [read_png(os.path.join(out, f"{n}_{size}_{w}.png")) for w in (sc, "vtk_cpu", "vtk_gpu")[:3 if gpu else 2]]
        rc = float(np.sqrt(np.mean((ims[0] - ims[1]) ** 2)))
        rg = float(np.sqrt(np.mean((ims[0] - ims[2]) ** 2))) if gpu else float("nan")
        ratios.append(c / s)
        f = next(l.split()[5] for l in open(results) if l.split()[:3] == [size, n, sc])
        gcols = f"{g:.1f} | {g/s:.2f}" if gpu else "- | -"
        gms, gratio = gcols.split(" | ")
        print(f"| {n} | {float(f):.3f} | {s:.1f} | {c:.1f} | {gms} | {c/s:.2f} | {gratio} | {rc:.4f} | {rg:.4f} |".replace("| nan |", "| - |"))
        if not gpu: ims.append(np.zeros_like(ims[0]))
        tiles.append(np.concatenate(ims, axis=1))
    print(f"\nmedian VTK CPU / sparsecast over the cases: {statistics.median(ratios):.2f}; smallest {min(ratios):.2f}")
    summary[(size, sc)] = ratios
    montage = np.concatenate(tiles, axis=0)
    path = os.path.join(out, f"montage_{size}{sc[len('sparsecast'):]}.png")
    write_png(path, (np.clip(montage, 0, 1) * 255 + 0.5).astype(np.uint8))
    print(f"montage (rows: {', '.join(names)}; columns: sparsecast, VTK CPU, VTK GPU): {path}")
if len(variants) > 1:  # the variants' ratios side by side, from the same VTK runs
    cols = [(size, sc) for size in sizes for sc in variants]
    print("\n### VTK CPU / sparsecast, every variant (same VTK runs)\n")
    print("| volume | " + " | ".join(f"{size} {sc[len('sparsecast-'):]}" for size, sc in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for k, n in enumerate(names):
        print(f"| {n} | " + " | ".join(f"{summary[c][k]:.2f}" for c in cols) + " |")
    print("| median | " + " | ".join(f"{statistics.median(summary[c]):.2f}" for c in cols) + " |")
    print("| smallest | " + " | ".join(f"{min(summary[c]):.2f}" for c in cols) + " |")
PY

# MIP of one and three channels against VTK's CPU MIP of one and three independent components
# (issues 28 and 31): tools/bench_channels.sh, same rounds and sizes, its own Xvfb and table.
# CHANNELS=0 leaves it out.
if [ "${CHANNELS:-1}" != 0 ]; then
  kill $XVFB 2> /dev/null || true
  echo
  echo "### MIP, 1 and 3 channels (tools/bench_channels.sh)"
  echo
  SIZES="$SIZES" ROUNDS="$ROUNDS" bash tools/bench_channels.sh
fi
