#!/usr/bin/env bash
# Issue 5's pig-heart-class run, end to end (a benchmark, not a CI test): synth streams a
# 2048x2048x2612 uint8 organ (10.4 GB) to disk, convert makes the brick file, render draws it on
# lavapipe from sparse images under a budget below the dense size, once per ESS mode. Prints a
# Markdown summary; the JSON stats stay in out/bench/pigheart/. Needs ~13 GB of disk and ~10 GB RAM.
#   tools/bench_pigheart.sh [BUDGET...]   (default: 4G; the dense size is 10.25 GiB of pages)
set -euo pipefail
cd "$(dirname "$0")/.."
BUDGETS=${*:-4G}
OUT=out/bench/pigheart
mkdir -p "$OUT"
[ -x build/sparsecast ] || bash tools/build.sh
RAW=$OUT/heart_2048x2048x2612_uint8.raw
SCV=$OUT/heart.scv
TF=ramp:89:255  # opaque tissue: 0.35 of the range and up
timed() {  # timed LOG cmd...: wall seconds and peak RSS (KiB) into LOG
  local log=$1; shift
  /usr/bin/time -f "wall %e s peak_rss_kib %M" -o "$log" "$@"
}
if [ ! -f "$RAW" ]; then
  timed "$OUT/synth.time" ./build/sparsecast synth --shape heart --dims 2048x2048x2612 --type uint8 -o "$RAW" >&2
fi
if [ ! -f "$SCV" ]; then
  timed "$OUT/convert.time" ./build/sparsecast convert "$RAW" -o "$SCV" --force >&2
fi
./build/sparsecast info "$SCV" --tf "$TF" --json > "$OUT/info.json"
RUNS=()
for budget in $BUDGETS; do
  for ess in chebyshev; do
    name=${budget}_$ess
    timed "$OUT/render_$name.time" ./build/sparsecast render "$SCV" --tf "$TF" --budget "$budget" --ess "$ess" \
      --size 1024x1024 --frames 3 -o "$OUT/heart_$name.png" --stats "$OUT/render_$name.json" >&2
    RUNS+=("$name")
  done
done
# Progressive streaming at the first budget: time to the first (coarse) frame vs the complete one.
first_budget=${BUDGETS%% *}
timed "$OUT/render_progressive.time" ./build/sparsecast render "$SCV" --tf "$TF" --budget "$first_budget" \
  --ess chebyshev --size 1024x1024 --progressive 4 -o "$OUT/heart_progressive.png" --stats "$OUT/render_progressive.json" >&2
python3 - "$OUT" "${RUNS[@]}" <<'PY'
import json, re, sys, os
out, runs = sys.argv[1], sys.argv[2:]
def tm(name):
    p = os.path.join(out, name)
    if not os.path.exists(p): return None, None
    m = re.search(r"wall ([\d.]+) s peak_rss_kib (\d+)", open(p).read())
    return float(m.group(1)), int(m.group(2)) / 1024
info = json.load(open(os.path.join(out, "info.json")))
s_wall, s_rss = tm("synth.time"); c_wall, c_rss = tm("convert.time")
print(f"volume: {info['dims']} {info['type']}, {info['bytes_uncompressed']/2**30:.2f} GiB in all levels, "
      f"file {info['file_bytes']/2**30:.2f} GiB (ratio {info['compression_ratio']:.2f})")
if s_wall: print(f"synth: {s_wall:.0f} s, peak RSS {s_rss:.0f} MiB")
if c_wall: print(f"convert: {c_wall:.1f} s ({info['bytes_uncompressed']/1e6/c_wall:.0f} MB/s of all levels), peak RSS {c_rss:.0f} MiB")
print()
print("| ESS | budget GiB | level | images | bricks total / occupied / resident / missing | dense GiB | resident GiB | peak RSS GiB | footprint GiB | footprint / budget | upload MB/s | first frame s | frame ms (median of 3) |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for name in runs:
    j = json.load(open(os.path.join(out, f"render_{name}.json")))
    wall, rss = tm(f"render_{name}.time")
    b = j["budget_bytes"]
    m = j["host_memory"]
    # Footprint: private memory + the page pool (lavapipe's pool is shared memory that RSS counts
    # only where a mapping has touched it), measured at the end of the run.
    foot = m["RssAnon_bytes"] + m["RssFile_bytes"] + j["page_pool_bytes"]
    print(f"| {j['ess']} | {b/2**30:.2f} | {j['level']} | {j['volume_images']} | {j['bricks_total']} / {j['bricks_occupied']} / "
          f"{j['bricks_resident']} / {j['bricks_missing']} | {j['bytes_dense']/2**30:.2f} | {j['bytes_resident']/2**30:.2f} | "
          f"{rss/1024:.2f} | {foot/2**30:.2f} | {foot/b:.2f} | {j['upload_mb_per_s']:.0f} | "
          f"{j['time_to_first_frame_ms']/1e3:.1f} | {j['frame_ms_median']:.0f} |")
print()
print("residency note:", j["residency_note"])
p = json.load(open(os.path.join(out, "render_progressive.json")))
b = p["budget_bytes"]
m = p["host_memory"]
foot = m["RssAnon_bytes"] + m["RssFile_bytes"] + p["page_pool_bytes"]
print()
print(f"progressive (--progressive 4, chebyshev, budget {b/2**30:.2f} GiB, blocks of {p['block']}): "
      f"first complete (stand-in, level {p['coarse_level']}) frame {p['first_frame_since_process_start_ms']/1e3:.2f} s "
      f"after the process started ({p['time_to_first_frame_ms']/1e3:.2f} s after the device's creation: plan {p['stream_plan_ms']/1e3:.2f} s, stand-in upload + maps {p['stream_start_ms']/1e3:.2f} s, "
      f"frame {p['progressive'][0]['frame_ms']/1e3:.2f} s); full budgeted quality "
      f"{p['progressive'][-1]['since_process_start_ms']/1e3:.1f} s after the process started; "
      f"metadata {p['overhead_bytes']/2**20:.0f} MiB = {100*p['overhead_bytes']/b:.1f} % of the budget; "
      f"fine bricks resident {p['bricks_resident']} ({p['bricks_resident']/14521:.2f}x the 14,521 of 2026-12-15); "
      f"footprint at the end {foot/2**30:.2f} GiB = {foot/b:.2f} x budget (peak RSS {m['VmHWM_bytes']/2**30:.2f} GiB)")
print()
print("| step | t s (since the process started) | fine bricks resident | needed missing | blocks fine / coarse | uncovered | wait ms | apply ms | maps ms | frame ms |")
print("|---|---|---|---|---|---|---|---|---|---|")
for k, st in enumerate(p["progressive"]):
    print(f"| {k} | {st['since_process_start_ms']/1e3:.1f} | {st['bricks_resident']} | {st['bricks_missing']} | {st['blocks_fine']} / "
          f"{st['blocks_coarse']} | {st['blocks_uncovered']} | {st['wait_ms']:.0f} | {st['apply_ms']:.0f} | "
          f"{st['maps_ms']:.0f} | {st['frame_ms']:.0f} |")
PY
