// libsparsecast_ffmpeg.so: the FFmpeg side of io/video_writer, loaded by it with dlopen when a
// movie is written (io/video_encoder_abi.h says why). H.264 through libx264 in MP4, or VP9 through
// libvpx in WebM; 8-bit RGB frames converted to YUV 4:2:0 (or 4:4:4), BT.709 limited range. It
// links FFmpeg only: nothing of sparsecast's, and no C++ exception crosses its interface.
#include <cstdio>
#include <exception>
#include <new>
#include <string>

#include "io/video_encoder_abi.h"

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/error.h>
#include <libavutil/log.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}

namespace {

struct Failure {
  std::string text;
};

std::string av_text(int code) {
  char buffer[AV_ERROR_MAX_STRING_SIZE] = {};
  av_strerror(code, buffer, sizeof buffer);
  return buffer;
}

void check(int code, const char* what) {
  if (code < 0) throw Failure{std::string(what) + ": " + av_text(code)};
}

void put(const std::string& text, char* err, size_t size) {
  if (size > 0) std::snprintf(err, size, "%s", text.c_str());
}

// The muxer writes through the program's sink (MP4 seeks back to patch sizes).
int write_packet(void* opaque, uint8_t* data, int size) {
  auto* sink = static_cast<SparsecastVideoSink*>(opaque);
  return sink->write(sink->opaque, data, size) == size ? size : AVERROR(EIO);
}

int64_t seek(void* opaque, int64_t offset, int whence) {
  auto* sink = static_cast<SparsecastVideoSink*>(opaque);
  if (whence == AVSEEK_SIZE) return sink->seek(sink->opaque, 0, SPARSECAST_SEEK_SIZE);
  return sink->seek(sink->opaque, offset, whence & ~AVSEEK_FORCE);
}

struct Encoder {
  SparsecastVideoParams params{};
  SparsecastVideoSink sink{};
  AVFormatContext* format = nullptr;
  AVIOContext* io = nullptr;
  AVCodecContext* codec = nullptr;
  AVStream* stream = nullptr;
  AVFrame* frame = nullptr;
  AVPacket* packet = nullptr;
  SwsContext* sws = nullptr;
  int64_t frames = 0;

  ~Encoder() {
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

  void open() {
    const bool h264 = params.h264 != 0;
    av_log_set_level(AV_LOG_ERROR);  // the encoders' own statistics are not ours to print
    const char* encoder_name = h264 ? "libx264" : "libvpx-vp9";
    const AVCodec* encoder = avcodec_find_encoder_by_name(encoder_name);
    if (!encoder) throw Failure{std::string("this FFmpeg has no ") + encoder_name + " encoder (Debian's libavcodec59 has both)"};
    check(avformat_alloc_output_context2(&format, nullptr, h264 ? "mp4" : "webm", nullptr), "the container");
    constexpr int kIoBuffer = 1 << 16;
    auto* buffer = static_cast<uint8_t*>(av_malloc(kIoBuffer));
    if (!buffer) throw Failure{"out of memory"};
    io = avio_alloc_context(buffer, kIoBuffer, 1, &sink, nullptr, write_packet, seek);
    if (!io) {
      av_free(buffer);
      throw Failure{"out of memory"};
    }
    format->pb = io;
    format->flags |= AVFMT_FLAG_CUSTOM_IO;

    codec = avcodec_alloc_context3(encoder);
    if (!codec) throw Failure{"out of memory"};
    codec->width = int(params.width);
    codec->height = int(params.height);
    codec->time_base = AVRational{1, int(params.fps)};
    codec->framerate = AVRational{int(params.fps), 1};
    codec->pix_fmt = params.chroma_444 ? AV_PIX_FMT_YUV444P : AV_PIX_FMT_YUV420P;
    codec->gop_size = int(params.fps) * 2;  // a keyframe every 2 s: seeking stays quick
    // Tagged BT.709 limited range, which is what the conversion below writes (decoders then
    // convert back with the same matrix).
    codec->colorspace = AVCOL_SPC_BT709;
    codec->color_primaries = AVCOL_PRI_BT709;
    codec->color_trc = AVCOL_TRC_IEC61966_2_1;  // sRGB, as the PNG
    codec->color_range = AVCOL_RANGE_MPEG;
    if (format->oformat->flags & AVFMT_GLOBALHEADER) codec->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
    const int crf = params.crf >= 0 ? params.crf : (h264 ? 16 : 15);
    av_opt_set_int(codec->priv_data, "crf", crf, 0);
    if (h264) {
      av_opt_set(codec->priv_data, "preset", "veryfast", 0);  // encoding keeps up with the renderer
      // Fidelity over psycho-visual tricks: a frame should be the still `render` draws (at 96x64,
      // crf 16 went from 36.6 dB to 42.8 dB PSNR against the PNG; tests/test_movie_cli.cpp).
      av_opt_set(codec->priv_data, "tune", "psnr", 0);
    } else {
      codec->bit_rate = 0;  // constant quality
      av_opt_set(codec->priv_data, "deadline", "good", 0);
      av_opt_set_int(codec->priv_data, "cpu-used", 5, 0);
      av_opt_set_int(codec->priv_data, "row-mt", 1, 0);
    }
    check(avcodec_open2(codec, encoder, nullptr), "opening the encoder");
    stream = avformat_new_stream(format, nullptr);
    if (!stream) throw Failure{"out of memory"};
    stream->time_base = codec->time_base;
    stream->avg_frame_rate = codec->framerate;
    check(avcodec_parameters_from_context(stream->codecpar, codec), "stream parameters");
    check(avformat_write_header(format, nullptr), "the header");

    frame = av_frame_alloc();
    packet = av_packet_alloc();
    if (!frame || !packet) throw Failure{"out of memory"};
    frame->format = codec->pix_fmt;
    frame->width = int(params.width);
    frame->height = int(params.height);
    check(av_frame_get_buffer(frame, 0), "a frame buffer");
    sws = sws_getContext(int(params.width), int(params.height), AV_PIX_FMT_RGB24, int(params.width), int(params.height),
                         codec->pix_fmt, SWS_BICUBIC | SWS_ACCURATE_RND, nullptr, nullptr, nullptr);
    if (!sws) throw Failure{"swscale cannot convert RGB to YUV at this size"};
    // RGB (full range) -> BT.709 limited range, as tagged above.
    const int* coefficients = sws_getCoefficients(SWS_CS_ITU709);
    sws_setColorspaceDetails(sws, coefficients, 1, coefficients, 0, 0, 1 << 16, 1 << 16);
  }

  void add(const uint8_t* rgb) {
    check(av_frame_make_writable(frame), "a frame buffer");
    const uint8_t* src[1] = {rgb};
    const int stride[1] = {int(params.width) * 3};
    sws_scale(sws, src, stride, 0, int(params.height), frame->data, frame->linesize);
    frame->pts = frames;
    check(avcodec_send_frame(codec, frame), "encoding");
    drain();
    ++frames;
  }

  void finish() {
    check(avcodec_send_frame(codec, nullptr), "flushing the encoder");
    drain();
    check(av_write_trailer(format), "the trailer");
    avio_flush(io);
    if (io->error < 0) check(io->error, "writing");
  }
};

// Runs f, turning every failure into -1 and text: nothing is thrown across the C interface.
template <class F>
int guarded(F&& f, char* err, size_t size) {
  try {
    f();
    return 0;
  } catch (const Failure& e) {
    put(e.text, err, size);
  } catch (const std::bad_alloc&) {
    put("out of memory", err, size);
  } catch (const std::exception& e) {
    put(e.what(), err, size);
  }
  return -1;
}

void* open_encoder(const SparsecastVideoParams* params, SparsecastVideoSink sink, char* err, size_t size) {
  Encoder* e = new (std::nothrow) Encoder;
  if (!e) return put("out of memory", err, size), nullptr;
  e->params = *params;
  e->sink = sink;
  if (guarded([&] { e->open(); }, err, size) != 0) {
    delete e;
    return nullptr;
  }
  return e;
}

int add_frame(void* e, const uint8_t* rgb, char* err, size_t size) {
  return guarded([&] { static_cast<Encoder*>(e)->add(rgb); }, err, size);
}
int finish(void* e, char* err, size_t size) {
  return guarded([&] { static_cast<Encoder*>(e)->finish(); }, err, size);
}
void close_encoder(void* e) { delete static_cast<Encoder*>(e); }

const SparsecastVideoApi kApi = {SPARSECAST_VIDEO_ABI, open_encoder, add_frame, finish, close_encoder};

}  // namespace

extern "C" __attribute__((visibility("default"))) const SparsecastVideoApi* sparsecast_video_api(void) { return &kApi; }
