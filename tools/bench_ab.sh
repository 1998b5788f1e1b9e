#!/usr/bin/env bash
# Interleaved A/B of two sparsecast binaries on the cases that issue 26's "Done when" names (a
# benchmark, not a CI test): the sparsecast side of tools/bench_peers.sh (five shared volumes,
# its camera and sample distance, 512x512, default options) and Table 1's preview rows
# (tools/bench_table1.sh: 1200x1200, --view +z, every skipping mode, ERT off and on). Rounds
# alternate which binary runs first; prints per case the median frame ms of each and their ratio.
#   tools/bench_ab.sh OLD_EXE NEW_EXE [ROUNDS] [FRAMES]      (default 3 rounds, 3 frames)
# CASES=upsampled runs Table 1's five upsampled rows instead (x4 king snake, x2 beetle and heart,
# made once by build/sparsecast_upsample into out/bench/ as bench_table1.sh makes them; about 5
# minutes per row and binary); CASES=all runs both; CASES=peers the five bench_peers volumes alone.
# Output files go to out/bench/ab/ (under the repository, ignored by git).
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=$1 NEW=$2 ROUNDS=${3:-3} FRAMES=${4:-3}
OUT=out/bench/ab
DATA=../shared/data
mkdir -p "$OUT"
RES=$OUT/results_${CASES:-preview}.txt
: > "$RES"
PEERS=(
  "mri|niivue_chris_t1_mri/niivue_chris_t1_mri_188x256x190_uint8.raw|188x256x190|40:150"
  "chest_ct|vtkjs_lidc2_chest_ct/vtkjs_lidc2_chest_ct_256x256x133_uint8.raw|256x256x133|100:220"
  "stag_beetle|osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw|416x208x124|172:3614"
  "kingsnake|osv_kingsnake/osv_kingsnake_256x256x199_uint8_from_zfp.raw|256x256x199|106:255"
  "marmoset|osv_marmoset_neurons/osv_marmoset_neurons_512x256x79_uint8_from_zfp.raw|512x256x79|60:255"
)
TABLE1=(
  "ks_0.67|osv_kingsnake/osv_kingsnake_256x256x199_uint8_from_zfp.raw|ramp:106:255"
  "ks_43.9|osv_kingsnake/osv_kingsnake_256x256x199_uint8_from_zfp.raw|ramp:26:255"
  "sb_3.95|osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw|ramp:172:3614"
  "ph_7.23|osv_pig_heart/osv_pig_heart_256x256x164_int16_from_zfp.raw|ramp:483:5008"
  "ph_0.483|osv_pig_heart/osv_pig_heart_256x256x164_int16_from_zfp.raw|ramp:665:5008"
)
if [ "${CASES:-preview}" = peers ]; then TABLE1=(); fi
if [ "${CASES:-preview}" != preview ] && [ "${CASES:-preview}" != peers ]; then
  . tools/upsampled.sh
  ks4=$PWD/$(upsampled "$DATA/osv_kingsnake/osv_kingsnake_256x256x199_uint8_from_zfp.raw" 4 out/bench)
  sb2=$PWD/$(upsampled "$DATA/osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw" 2 out/bench)
  ph2=$PWD/$(upsampled "$DATA/osv_pig_heart/osv_pig_heart_256x256x164_int16_from_zfp.raw" 2 out/bench)
  UPSAMPLED=(
    "ks_x4_0.67|$ks4|ramp:102:242"
    "ks_x4_43.9|$ks4|ramp:34:242"
    "sb_x2_3.95|$sb2|ramp:242:2654"
    "ph_x2_7.23|$ph2|ramp:473:2546"
    "ph_x2_0.483|$ph2|ramp:615:2546"
  )
  if [ "$CASES" = upsampled ]; then TABLE1=("${UPSAMPLED[@]}"); PEERS=(); else TABLE1+=("${UPSAMPLED[@]}"); fi
fi
for round in $(seq "$ROUNDS"); do
  if [ $((round % 2)) = 1 ]; then order="old new"; else order="new old"; fi
  for c in ${PEERS[@]+"${PEERS[@]}"}; do
    IFS='|' read -r name file dims ramp <<< "$c"
    read -r eye at sampling <<< "$(/usr/bin/python3 tools/peer_camera.py "$dims")"
    for who in $order; do
      exe=$OLD; [ "$who" = new ] && exe=$NEW
      "$exe" render "$DATA/$file" --tf "ramp:$ramp" --size 512x512 --sampling "$sampling" --eye "$eye" --at "$at" \
        --up 0,-1,0 --fov 30 --frames 5 --stats "$OUT/p.json" -o "$OUT/p_$who.png" > /dev/null 2>&1
      ms=$(/usr/bin/python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['frame_ms_median'])" "$OUT/p.json")
      echo "peers_$name $who $round $ms" >> "$RES"
    done
  done
  for c in ${TABLE1[@]+"${TABLE1[@]}"}; do
    IFS='|' read -r name file tf <<< "$c"
    vol=$file; [[ $file = /* ]] || vol=$DATA/$file
    for who in $order; do
      exe=$OLD; [ "$who" = new ] && exe=$NEW
      "$exe" bench "$vol" --tf "$tf" --view +z --size 1200x1200 --frames "$FRAMES" --device lavapipe \
        --label "$name" --json "$OUT/t.json" > /dev/null 2>&1
      /usr/bin/python3 - "$OUT/t.json" "$name" "$who" "$round" >> "$RES" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
for k, run in enumerate(j["runs"]):  # ERT off, then on
    for mode, r in run.items():
        if isinstance(r, dict) and "frame_ms_median" in r:
            print(f"t1_{sys.argv[2]}_{mode}_ert{'on' if k else 'off'} {sys.argv[3]} {sys.argv[4]} {r['frame_ms_median']}")
PY
    done
  done
  echo "bench_ab: round $round done" >&2
done
/usr/bin/python3 - "$RES" <<'PY'
import collections, statistics, sys
t = collections.defaultdict(list)
for line in open(sys.argv[1]):
    case, who, _, ms = line.split()
    t[(case, who)].append(float(ms))
cases = list(dict.fromkeys(k[0] for k in t))
print("| case | old ms | new ms | new / old |\n|---|---|---|---|")
worst = 0
for c in cases:
    o, n = statistics.median(t[(c, "old")]), statistics.median(t[(c, "new")])
    worst = max(worst, n / o)
    print(f"| {c} | {o:.2f} | {n:.2f} | {n / o:.3f} |")
print(f"\nworst new/old: {worst:.3f}")
PY
