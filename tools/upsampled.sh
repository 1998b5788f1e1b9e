# Sourced by tools/bench_table1.sh and tools/bench_ab.sh: Table 1's upsampled volumes.
# upsampled RAW FACTOR DIR: the volume RAW upsampled (trilinear) by FACTOR, made once into DIR by
# build/sparsecast_upsample (named NAME_xFACTOR_WxHxD_TYPE.raw); prints its path.
upsampled() {
  local name existing
  name=$(basename "$1" | sed 's/_[0-9]*x[0-9]*x[0-9]*_.*//')
  existing=$(ls "$3"/"${name}"_x"$2"_*.raw 2>/dev/null | head -1 || true)
  if [ -n "$existing" ]; then echo "$existing"; else ./build/sparsecast_upsample "$1" "$2" "$3"; fi
}
