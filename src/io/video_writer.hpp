#pragma once
// A movie file written with Debian's FFmpeg libraries (issue 33): H.264 through libx264 in MP4,
// or VP9 through libvpx in WebM, chosen by the output's extension; frames are 8-bit RGB (the PNG's
// bytes: quantize_channel of the colour over black) converted to YUV 4:2:0 (or 4:4:4), BT.709, limited range.
// The file goes through a temporary sibling (util/atomic_file) renamed only by finish(), so an
// error or a SIGINT leaves nothing under the final name. Without FFmpeg at build time the class
// exists and its constructor throws one line saying so (PNG sequences do not need it).
#include <cstdint>
#include <memory>
#include <string>

#include "core/image.hpp"

namespace sparsecast {

enum class VideoCodec { H264, VP9 };

struct VideoOptions {
  unsigned width = 0, height = 0;  // even, at least 16 (4:2:0 halves the chroma)
  unsigned fps = 30;
  // 4:4:4 keeps every pixel's colour (no chroma subsampling): the still's colours at sharp edges
  // of saturated tables (a 96x64 orange frame: 35.8 dB even lossless at 4:2:0), at the cost of
  // players (H.264 High 4:4:4 and VP9 profile 1 are not played everywhere). 4:2:0 by default.
  bool chroma_444 = false;
  int crf = -1;  // -1: the codec's default here (H.264 16, VP9 15: about 40 dB PSNR or better against the PNG even at 96x64)
};

// The codec an output path asks for: ".mp4" H.264, ".webm" VP9; nullopt-like false otherwise.
bool video_codec_for(const std::string& path, VideoCodec& codec);
// True when this build can write video (FFmpeg was found by CMake).
bool video_available();
// Range checks before any work (one-line Error): even size >= 16, fps 1..240, crf in the codec's
// range (H.264 0..51, VP9 0..63).
void check_video_options(VideoCodec codec, const VideoOptions& options);

class VideoWriter {
 public:
  VideoWriter(const std::string& path, VideoCodec codec, const VideoOptions& options);
  ~VideoWriter();
  VideoWriter(const VideoWriter&) = delete;
  VideoWriter& operator=(const VideoWriter&) = delete;
  // The next frame (of the options' size); throws Error on an encoder or write failure.
  void add_frame(const ImageRGBA& image);
  // Drains the encoder, writes the trailer and renames the file into place.
  void finish();
  uint64_t frames() const { return frames_; }

 private:
  struct State;
  std::unique_ptr<State> state_;
  uint64_t frames_ = 0;
};

}  // namespace sparsecast
