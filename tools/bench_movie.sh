#!/usr/bin/env bash
# Issue 33's movie benchmark (docs/benchmarks.md, "Movies"): a 240-frame 360-degree turntable of
# the shared stag beetle at 1024x768 to MP4 (ffprobe's frame count and size, PSNR of frames against
# `render --scene` of each frame's scene, wall time against the frames' drawing time), then the
# same beetle as a brick file streamed under an 8 MiB budget (60 frames, full quality and
# --progressive). Run from the repository root after tools/build.sh; writes into ${OUT:-/tmp/bench_movie}.
set -u
S=$PWD/build/sparsecast
V=$PWD/../shared/data/osv_stag_beetle/osv_stag_beetle_416x208x124_uint16_from_zfp.raw
OUT=${OUT:-/tmp/bench_movie}
mkdir -p "$OUT" && cd "$OUT"
psnr() { ffmpeg -i "$1" -i "$2" -lavfi psnr -f null - 2>&1 | grep -o 'average:[0-9.]*'; }
frame() { ffmpeg -v error -y -i "$1" -vf "select=eq(n\,$2)" -frames:v 1 "$3"; }

$S render $V --size 1024x768 --frames 10 -o still.png 2>&1 | tail -1
A="$V --size 1024x768 --turntable 360 --frames 240"
/usr/bin/time -f "movie wall %e s, peak RSS %M KiB" $S movie $A -o beetle.mp4 2>&1 | grep -v "^movie: \|device:"
ffprobe -v error -count_frames -select_streams v:0 -show_entries stream=nb_read_frames,width,height,codec_name,pix_fmt -of csv=p=0 beetle.mp4
ls -l beetle.mp4
for k in 0 60 120 239; do
  $S movie $A --scene-of-frame $k -o s$k.json >/dev/null 2>&1
  $S render --scene s$k.json -o r$k.png >/dev/null 2>&1
  frame beetle.mp4 $k d$k.png
  echo "frame $k: $(psnr d$k.png r$k.png)"
done

[ -f beetle.scv ] || $S convert $V -o beetle.scv >/dev/null 2>&1
A="beetle.scv --size 1024x768 --budget 8M --turntable 360 --frames 60"
/usr/bin/time -f "streamed: movie wall %e s, peak RSS %M KiB" $S movie $A -o sbeetle.mp4 2>&1 | grep -v "^movie: \|device:"
/usr/bin/time -f "streamed --progressive: movie wall %e s, peak RSS %M KiB" $S movie $A --progressive -o pbeetle.mp4 2>&1 | grep -v "^movie: \|device:\|^sparse"
ffprobe -v error -count_frames -select_streams v:0 -show_entries stream=nb_read_frames,width,height -of csv=p=0 sbeetle.mp4
$S movie $A --scene-of-frame 30 -o ss30.json >/dev/null 2>&1
$S render --scene ss30.json -o sr30.png >/dev/null 2>&1
frame sbeetle.mp4 30 sd30.png
echo "streamed frame 30: $(psnr sd30.png sr30.png)"
