#include "io/video_writer.hpp"

#include <cctype>
#include <cstdio>
#include <vector>
#include <string>

#include "util/atomic_file.hpp"
#include "util/error.hpp"

#if SPARSECAST_HAVE_FFMPEG
extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/error.h>
#include <libavutil/log.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}
#endif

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

#if SPARSECAST_HAVE_FFMPEG

namespace {

std::string av_text(int code) {
  char buffer[AV_ERROR_MAX_STRING_SIZE] = {};
  av_strerror(code, buffer, sizeof buffer);
  return buffer;
}

// The muxer writes into the AtomicFile's temporary through these callbacks (MP4 seeks back to
// patch sizes), so that the final name only ever holds a complete file.
int write_packet(void* opaque, uint8_t* data, int size) {
  auto* file = static_cast<AtomicFile*>(opaque);
  try {
    file->write(data, size_t(size));
  } catch (const Error&) {
    return AVERROR(EIO);
  }
  return size;
}

int64_t seek(void* opaque, int64_t offset, int whence) {
  FILE* f = static_cast<AtomicFile*>(opaque)->handle();
  if (whence == AVSEEK_SIZE) {
    const off_t here = ftello(f);
    if (fseeko(f, 0, SEEK_END) != 0) return -1;
    const off_t size = ftello(f);
    fseeko(f, here, SEEK_SET);
    return size;
  }
  whence &= ~AVSEEK_FORCE;
  if (fseeko(f, off_t(offset), whence) != 0) return -1;
  return ftello(f);
}

}  // namespace

struct VideoWriter::State {
  std::string path;
  VideoOptions options;
  std::unique_ptr<AtomicFile> file;
  AVFormatContext* format = nullptr;
  AVIOContext* io = nullptr;
  AVCodecContext* codec = nullptr;
  AVStream* stream = nullptr;
  AVFrame* frame = nullptr;
  AVPacket* packet = nullptr;
  SwsContext* sws = nullptr;
  std::vector<uint8_t> rgb;

  ~State() {
    sws_freeContext(sws);
    av_packet_free(&packet);
    av_frame_free(&frame);
    avcodec_free_context(&codec);
    if (format) avformat_free_context(format);
    if (io) {
      av_freep(&io->buffer);
      avio_context_free(&io);
    }
  }

  void check(int code, const char* what) const {
    if (code < 0) throw Error("writing video '" + path + "': " + what + ": " + av_text(code));
  }

  // Everything the encoder has ready goes to the muxer.
  void drain() {
    for (;;) {
      const int r = avcodec_receive_packet(codec, packet);
      if (r == AVERROR(EAGAIN) || r == AVERROR_EOF) return;
      check(r, "encoding");
      av_packet_rescale_ts(packet, codec->time_base, stream->time_base);
      packet->stream_index = stream->index;
      check(av_interleaved_write_frame(format, packet), "writing a packet");
    }
  }
};

VideoWriter::VideoWriter(const std::string& path, VideoCodec kind, const VideoOptions& options)
    : state_(std::make_unique<State>()) {
  check_video_options(kind, options);
  State& s = *state_;
  s.path = path;
  s.options = options;
  av_log_set_level(AV_LOG_ERROR);  // the encoders' own statistics are not ours to print
  const char* encoder_name = kind == VideoCodec::H264 ? "libx264" : "libvpx-vp9";
  const AVCodec* encoder = avcodec_find_encoder_by_name(encoder_name);
  if (!encoder) throw Error(std::string("this FFmpeg has no ") + encoder_name + " encoder (Debian's libavcodec59 has both)");
  s.file = std::make_unique<AtomicFile>(path);
  if (s.file->is_stream()) throw Error("a video is written to a regular file (its muxer seeks), not '" + path + "'");
  s.check(avformat_alloc_output_context2(&s.format, nullptr, kind == VideoCodec::H264 ? "mp4" : "webm", nullptr),
          "the container");
  constexpr int kIoBuffer = 1 << 16;
  auto* buffer = static_cast<uint8_t*>(av_malloc(kIoBuffer));
  if (!buffer) throw Error("out of memory");
  s.io = avio_alloc_context(buffer, kIoBuffer, 1, s.file.get(), nullptr, write_packet, seek);
  if (!s.io) {
    av_free(buffer);
    throw Error("out of memory");
  }
  s.format->pb = s.io;
  s.format->flags |= AVFMT_FLAG_CUSTOM_IO;

  s.codec = avcodec_alloc_context3(encoder);
  s.codec->width = int(options.width);
  s.codec->height = int(options.height);
  s.codec->time_base = AVRational{1, int(options.fps)};
  s.codec->framerate = AVRational{int(options.fps), 1};
  s.codec->pix_fmt = options.chroma_444 ? AV_PIX_FMT_YUV444P : AV_PIX_FMT_YUV420P;
  s.codec->gop_size = int(options.fps) * 2;  // a keyframe every 2 s: seeking stays quick
  // Tagged BT.709 limited range, which is what the conversion below writes (decoders then convert
  // back with the same matrix).
  s.codec->colorspace = AVCOL_SPC_BT709;
  s.codec->color_primaries = AVCOL_PRI_BT709;
  s.codec->color_trc = AVCOL_TRC_IEC61966_2_1;  // sRGB, as the PNG
  s.codec->color_range = AVCOL_RANGE_MPEG;
  if (s.format->oformat->flags & AVFMT_GLOBALHEADER) s.codec->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  const int crf = options.crf >= 0 ? options.crf : (kind == VideoCodec::H264 ? 16 : 15);
  av_opt_set_int(s.codec->priv_data, "crf", crf, 0);
  if (kind == VideoCodec::H264) {
    av_opt_set(s.codec->priv_data, "preset", "veryfast", 0);  // encoding keeps up with the renderer
    // Fidelity over psycho-visual tricks: a frame should be the still `render` draws (at 96x64,
    // crf 16 went from 36.6 dB to 42.8 dB PSNR against the PNG; tests/test_movie_cli.cpp).
    av_opt_set(s.codec->priv_data, "tune", "psnr", 0);
  } else {
    s.codec->bit_rate = 0;  // constant quality
    av_opt_set(s.codec->priv_data, "deadline", "good", 0);
    av_opt_set_int(s.codec->priv_data, "cpu-used", 5, 0);
    av_opt_set_int(s.codec->priv_data, "row-mt", 1, 0);
  }
  s.check(avcodec_open2(s.codec, encoder, nullptr), "opening the encoder");
  s.stream = avformat_new_stream(s.format, nullptr);
  if (!s.stream) throw Error("out of memory");
  s.stream->time_base = s.codec->time_base;
  s.stream->avg_frame_rate = s.codec->framerate;
  s.check(avcodec_parameters_from_context(s.stream->codecpar, s.codec), "stream parameters");
  s.check(avformat_write_header(s.format, nullptr), "the header");

  s.frame = av_frame_alloc();
  s.packet = av_packet_alloc();
  if (!s.frame || !s.packet) throw Error("out of memory");
  s.frame->format = s.codec->pix_fmt;
  s.frame->width = int(options.width);
  s.frame->height = int(options.height);
  s.check(av_frame_get_buffer(s.frame, 0), "a frame buffer");
  s.sws = sws_getContext(int(options.width), int(options.height), AV_PIX_FMT_RGB24, int(options.width),
                         int(options.height), s.codec->pix_fmt, SWS_BICUBIC | SWS_ACCURATE_RND, nullptr, nullptr,
                         nullptr);
  if (!s.sws) throw Error("swscale cannot convert RGB to YUV at this size");
  // RGB (full range) -> BT.709 limited range, as tagged above.
  const int* coefficients = sws_getCoefficients(SWS_CS_ITU709);
  sws_setColorspaceDetails(s.sws, coefficients, 1, coefficients, 0, 0, 1 << 16, 1 << 16);
  s.rgb.resize(size_t(options.width) * options.height * 3);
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
  s.check(av_frame_make_writable(s.frame), "a frame buffer");
  const uint8_t* src[1] = {s.rgb.data()};
  const int stride[1] = {int(image.width) * 3};
  sws_scale(s.sws, src, stride, 0, int(image.height), s.frame->data, s.frame->linesize);
  s.frame->pts = int64_t(frames_);
  s.check(avcodec_send_frame(s.codec, s.frame), "encoding");
  s.drain();
  ++frames_;
}

void VideoWriter::finish() {
  State& s = *state_;
  s.check(avcodec_send_frame(s.codec, nullptr), "flushing the encoder");
  s.drain();
  s.check(av_write_trailer(s.format), "the trailer");
  avio_flush(s.io);
  if (s.io->error < 0) s.check(s.io->error, "writing");
  s.file->commit();
}

#else  // no FFmpeg at build time

struct VideoWriter::State {};

VideoWriter::VideoWriter(const std::string&, VideoCodec, const VideoOptions&) {
  throw Error("writing MP4 or WebM needs FFmpeg (libavcodec-dev, libavformat-dev, libswscale-dev at build time); "
              "a PNG sequence (-o DIR/%05d.png) works without it");
}
VideoWriter::~VideoWriter() = default;
void VideoWriter::add_frame(const ImageRGBA&) {}
void VideoWriter::finish() {}

#endif

}  // namespace sparsecast
