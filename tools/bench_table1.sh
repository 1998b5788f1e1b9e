#!/usr/bin/env bash
# Table 1 of Deakin & Knackstedt on this machine: each volume and transfer function rendered at
# 1200x1200, axis-aligned orthographic (+z), with --ess none, block, chebyshev, anisotropic and
# chebyshev with cell skipping (where the volume has a cell map: B = 4), at the default block size, ERT off (as in
# the paper) and on. Transfer functions are ramps whose lower end is chosen to hit the paper's
# occupancies. Runs twice per volume family: on the shared previews as shipped, and on the
# previews upsampled (trilinear) towards the paper's resolution, where blocks of 4^3 voxels are
# as large relative to the features as in the paper. Not a test: takes ~30 minutes on 2 cores.
# Writes out/bench/table1_*.json and replaces the Table 1 section of docs/benchmarks.md.
#   tools/bench_table1.sh [FRAMES]
set -euo pipefail
cd "$(dirname "$0")/.."
FRAMES=${1:-3}
DATA=../shared/data
OUT=out/bench
mkdir -p "$OUT"
[ -x build/sparsecast ] && [ -x build/sparsecast_upsample ] || bash tools/build.sh

ks=$DATA/osv_kingsnake/osv_kingsnake_256x256x199_uint8_from_zfp.raw
sb=$DATA/osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw
ph=$DATA/osv_pig_heart/osv_pig_heart_256x256x164_int16_from_zfp.raw
for f in "$ks" "$sb" "$ph"; do
  [ -f "$f" ] || { echo "bench_table1: missing $f" >&2; exit 1; }
done
. tools/upsampled.sh
ks4=$(upsampled "$ks" 4 "$OUT")
sb2=$(upsampled "$sb" 2 "$OUT")
ph2=$(upsampled "$ph" 2 "$OUT")

# label | volume | transfer function | paper row it matches
CASES=(
  "kingsnake 0.67%|$ks|ramp:106:255|King snake 0.670%"
  "kingsnake 43.9%|$ks|ramp:26:255|King snake 43.90%"
  "stag beetle 3.95%|$sb|ramp:172:3614|Stag beetle 3.95%"
  "pig heart 7.23%|$ph|ramp:483:5008|(Present 7.23%)"
  "pig heart 0.483%|$ph|ramp:665:5008|(Present 0.483%)"
  "kingsnake x4 0.67%|$ks4|ramp:102:242|King snake 0.670%"
  "kingsnake x4 43.9%|$ks4|ramp:34:242|King snake 43.90%"
  "stag beetle x2 3.95%|$sb2|ramp:242:2654|Stag beetle 3.95%"
  "pig heart x2 7.23%|$ph2|ramp:473:2546|(Present 7.23%)"
  "pig heart x2 0.483%|$ph2|ramp:615:2546|(Present 0.483%)"
)
i=0
for c in "${CASES[@]}"; do
  IFS='|' read -r label vol tf paper <<<"$c"
  echo "== $label ($vol, $tf)"
  ./build/sparsecast bench "$vol" --tf "$tf" --view +z --size 1200x1200 --frames "$FRAMES" \
    --device lavapipe --label "$label" --json "$OUT/table1_$i.json"
  python3 - "$OUT/table1_$i.json" "$paper" "$vol" "$tf" <<'PY'
import json, sys
j = json.load(open(sys.argv[1])); j["paper_row"] = sys.argv[2]; j["volume"] = sys.argv[3]; j["tf"] = sys.argv[4]
json.dump(j, open(sys.argv[1], "w"), indent=2)
PY
  i=$((i + 1))
done

python3 - "$OUT" "$FRAMES" <<'PY'
import glob, json, os, platform, subprocess, sys
out, frames = sys.argv[1], sys.argv[2]
rows = [json.load(open(p)) for p in sorted(glob.glob(f"{out}/table1_*.json"), key=lambda p: int(p.rsplit('_', 1)[1].split('.')[0]))]
def cpu():
    for line in open('/proc/cpuinfo'):
        if line.startswith('model name'): return line.split(':', 1)[1].strip()
    return platform.processor()
lines = ["<!-- table1:begin -->",
         f"Machine: {os.cpu_count()} cores ({cpu()}), Mesa lavapipe `{rows[0]['device']}`; "
         f"1200x1200, `--view +z`, the default block size B (column B: 1 or 2 where lavapipe's auto choice allows, else 4), filter {rows[0].get('filter', 'exact')}, median of {frames} frames (GPU timestamps). "
         "Command: `tools/bench_table1.sh`. Every skipping image was bit-identical to `--ess none` "
         "(`bit_identical_to_none` in the JSON) unless marked.", "",
         "| volume (dims) | paper row | B | occupied voxels | occupied blocks | ERT | none ms | block ms | block speed-up | Chebyshev ms | Chebyshev speed-up | anisotropic ms | anisotropic speed-up | Chebyshev + cells ms | Chebyshev + cells speed-up | samples/ray none / skipping / + cells | map samples/ray block / Chebyshev / anisotropic | distance map ms | octant maps ms |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
speed = {e: {"block": [], "chebyshev": [], "anisotropic": [], "cells": [], "cells_rows": []} for e in (False, True)}
for r in rows:
    dims = "x".join(str(d) for d in r["dims"])
    for run in r["runs"]:
        n, b, c, a = run["none"], run["block"], run["chebyshev"], run["anisotropic"]
        cl = run.get("cells")  # Chebyshev with cell skipping (volumes that can have a cell map)
        same = "" if all(m["bit_identical_to_none"] for m in (b, c, a) + ((cl,) if cl else ())) else " (NOT identical)"
        for k, m in (("block", b), ("chebyshev", c), ("anisotropic", a)): speed[run["ert"]][k].append(m["speedup"])
        # Without a cell map the row's best skipping stands in (Chebyshev's figure), so that the
        # mean covers every row; the rows that had one are counted.
        speed[run["ert"]]["cells"].append(cl["speedup"] if cl else c["speedup"])
        speed[run["ert"]]["cells_rows"].append(1 if cl else 0)
        cells_ms = f"{cl['frame_ms_median']:.0f}" if cl else "-"
        cells_x = f"{cl['speedup']:.2f}x" if cl else "- (no cell map)"
        cells_spr = f" / {cl['samples_per_ray']:.1f}" if cl else ""

        lines.append(f"| {r['label']} ({dims}) | {r['paper_row']} | {r['block']} | {100*r['occupied_voxel_fraction']:.3f}% | "
                     f"{100*r['occupied_block_fraction']:.2f}% | {'on' if run['ert'] else 'off'} | {n['frame_ms_median']:.0f} | "
                     f"{b['frame_ms_median']:.0f} | {b['speedup']:.2f}x | {c['frame_ms_median']:.0f} | {c['speedup']:.2f}x | "
                     f"{a['frame_ms_median']:.0f} | {a['speedup']:.2f}x{same} | {cells_ms} | {cells_x} | "
                     f"{n['samples_per_ray']:.1f} / {c['samples_per_ray']:.1f}{cells_spr} | {b['map_samples_per_ray']:.1f} / {c['map_samples_per_ray']:.1f} / {a['map_samples_per_ray']:.1f} | "
                     f"{r['distance_map_ms']:.1f} | {r.get('octant_maps_ms', 0):.1f} |")
def mean(v): return sum(v) / len(v) if v else 0
half = len(rows) // 2
lines += ["", "Average speed-ups (ERT off, the paper's setting): "
          f"previews as shipped: block {mean(speed[False]['block'][:half]):.2f}x, Chebyshev {mean(speed[False]['chebyshev'][:half]):.2f}x, anisotropic {mean(speed[False]['anisotropic'][:half]):.2f}x; "
          f"upsampled towards the paper's resolution: block {mean(speed[False]['block'][half:]):.2f}x, Chebyshev {mean(speed[False]['chebyshev'][half:]):.2f}x, anisotropic {mean(speed[False]['anisotropic'][half:]):.2f}x. "
          f"Chebyshev + cell skipping (`--cells`; rows without a cell map count with Chebyshev's figure): previews {mean(speed[False]['cells'][:half]):.2f}x "
          f"({sum(speed[False]['cells_rows'][:half])} of {half} rows with a cell map), upsampled {mean(speed[False]['cells'][half:]):.2f}x "
          f"({sum(speed[False]['cells_rows'][half:])} of {len(rows) - half}). "
          "Paper (GTX 1070): block 3.2x, Chebyshev 5.3x.", "<!-- table1:end -->"]
doc = open("docs/benchmarks.md").read()
block = "\n".join(lines)
if "<!-- table1:begin -->" in doc:
    a = doc.index("<!-- table1:begin -->"); b = doc.index("<!-- table1:end -->") + len("<!-- table1:end -->")
    doc = doc[:a] + block + doc[b:]
else:
    doc += "\n## Table 1: empty-space skipping\n\n" + block + "\n"
open("docs/benchmarks.md", "w").write(doc)
print(block)
PY
