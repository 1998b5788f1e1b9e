#include "io/video_writer.hpp"

// The encoding itself is in the FFmpeg module (io/ffmpeg/video_encoder.cpp), loaded on the first
// movie (io/video_encoder_abi.h says why); this side checks, quantises and owns the file.
#include <cctype>
#include <cstdio>
#include <filesystem>
#include <vector>
#include <string>

#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "util/module_loader.hpp"

#include "io/video_encoder_abi.h"

namespace sparsecast {

bool video_codec_for(const std::string& path, VideoCodec& codec) {
  auto ends_with = [&](const char* tail) {
    const std::string t(tail);
    if (path.size() < t.size()) return false;
    for (size_t i = 0; i < t.size(); ++i)
      if (std::tolower(static_cast<unsigned char>(path[path.size() - t.size() + i])) != t[i]) return false;
    return true;
  };
  if (ends_with(".mp4")) return codec = VideoCodec::H264, true;
  if (ends_with(".webm")) return codec = VideoCodec::VP9, true;
  return false;
}

bool video_available() { return SPARSECAST_HAVE_FFMPEG != 0; }

void check_video_options(VideoCodec codec, const VideoOptions& o) {
  if (o.width < 16 || o.height < 16 || o.width % 2 || o.height % 2)
    throw Error("a video's frames need an even width and height of at least 16 (YUV 4:2:0): " + std::to_string(o.width) +
                "x" + std::to_string(o.height));
  if (o.fps < 1 || o.fps > 240) throw Error("--fps must be 1..240, not " + std::to_string(o.fps));
  const int max_crf = codec == VideoCodec::H264 ? 51 : 63;
  if (o.crf != -1 && (o.crf < 0 || o.crf > max_crf))
    throw Error("--crf must be 0.." + std::to_string(max_crf) + " for " + (codec == VideoCodec::H264 ? "H.264" : "VP9") +
                ", not " + std::to_string(o.crf));
}

namespace {

#if SPARSECAST_HAVE_FFMPEG
// Loaded once, on the first movie (util/module_loader); never unloaded (FFmpeg keeps global state).
const SparsecastVideoApi& video_api() {
  static const SparsecastVideoApi* api = [] {
    const std::string what = "writing MP4 or WebM";
    auto fn = reinterpret_cast<SparsecastVideoApiFn>(module_symbol(
        "libsparsecast_ffmpeg.so", SPARSECAST_VIDEO_API_SYMBOL, what, "; a PNG sequence (-o DIR/%05d.png) works without it"));
    const SparsecastVideoApi* a = fn();
    if (!a || a->abi != SPARSECAST_VIDEO_ABI)
      throw Error(what + ": libsparsecast_ffmpeg.so is not this sparsecast's encoder module (rebuild it)");
    return a;
  }();
  return *api;
}

int sink_write(void* opaque, const uint8_t* data, int size) {
  try {
    static_cast<AtomicFile*>(opaque)->write(data, size_t(size));
  } catch (const Error&) {
    return -1;
  }
  return size;
}

int64_t sink_seek(void* opaque, int64_t offset, int whence) {
  FILE* f = static_cast<AtomicFile*>(opaque)->handle();
  if (whence == SPARSECAST_SEEK_SIZE) {
    const off_t here = ftello(f);
    if (fseeko(f, 0, SEEK_END) != 0) return -1;
    const off_t size = ftello(f);
    fseeko(f, here, SEEK_SET);
    return size;
  }
  if (fseeko(f, off_t(offset), whence) != 0) return -1;
  return ftello(f);
}
#endif

}  // namespace

struct VideoWriter::State {
  std::string path;
  VideoOptions options;
  std::unique_ptr<AtomicFile> file;
  const SparsecastVideoApi* api = nullptr;
  void* encoder = nullptr;
  std::vector<uint8_t> rgb;
  char err[512] = {};

  ~State() {
    if (encoder) api->close(encoder);
  }
  void check(int code) const {
    if (code != 0) throw Error("writing video '" + path + "': " + err);
  }
};

VideoWriter::VideoWriter(const std::string& path, VideoCodec kind, const VideoOptions& options)
    : state_(std::make_unique<State>()) {
  check_video_options(kind, options);
#if SPARSECAST_HAVE_FFMPEG
  State& s = *state_;
  s.path = path;
  s.options = options;
  s.api = &video_api();
  s.file = std::make_unique<AtomicFile>(path);
  if (s.file->is_stream()) throw Error("a video is written to a regular file (its muxer seeks), not '" + path + "'");
  const SparsecastVideoParams params{options.width, options.height, options.fps, kind == VideoCodec::H264 ? 1 : 0,
                                     options.chroma_444 ? 1 : 0, options.crf};
  s.encoder = s.api->open(&params, SparsecastVideoSink{s.file.get(), sink_write, sink_seek}, s.err, sizeof s.err);
  if (!s.encoder) s.check(-1);
  s.rgb.resize(size_t(options.width) * options.height * 3);
#else
  (void)path;
  throw Error("writing MP4 or WebM needs FFmpeg (libavcodec-dev, libavformat-dev, libswscale-dev at build time); "
              "a PNG sequence (-o DIR/%05d.png) works without it");
#endif
}

VideoWriter::~VideoWriter() = default;  // without finish(): the AtomicFile removes the temporary

void VideoWriter::add_frame(const ImageRGBA& image) {
  State& s = *state_;
  if (image.width != s.options.width || image.height != s.options.height)
    throw Error("video frame of " + std::to_string(image.width) + "x" + std::to_string(image.height) + ", expected " +
                std::to_string(s.options.width) + "x" + std::to_string(s.options.height));
  // The PNG's bytes (core/image.hpp quantize_channel), so a decoded frame compares with `render`.
  for (size_t i = 0, n = size_t(image.width) * image.height; i < n; ++i)
    for (int c = 0; c < 3; ++c) s.rgb[i * 3 + c] = quantize_channel(image.pixels[i * 4 + c]);
  s.check(s.api->add_frame(s.encoder, s.rgb.data(), s.err, sizeof s.err));
  ++frames_;
}

void VideoWriter::finish() {
  State& s = *state_;
  s.check(s.api->finish(s.encoder, s.err, sizeof s.err));
  s.file->commit();
}

}  // namespace sparsecast
