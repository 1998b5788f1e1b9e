#pragma once
// The C interface between io/video_writer (in every sparsecast program) and the FFmpeg encoder
// module, libsparsecast_ffmpeg.so (src/io/ffmpeg/video_encoder.cpp), which video_writer loads with
// dlopen only when a movie is written: linked into the program, FFmpeg's libraries and what they
// pull in (about 110 shared objects: x264, x265, aom, cairo, ...) were loaded by every command at
// start, about 60 ms warm and more with a cold page cache (docs/benchmarks.md, issue 31 item 5).
// Plain C types only, so that the module and the program need not share a C++ runtime's layout;
// errors come back as text in a caller's buffer.
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define SPARSECAST_VIDEO_ABI 1

// Where the muxer's bytes go (the program's temporary file): write returns the bytes written or
// a negative number; seek follows fseeko (whence SEEK_SET/CUR/END) and returns the new offset, or
// the size for whence == SPARSECAST_SEEK_SIZE; -1 on failure.
#define SPARSECAST_SEEK_SIZE 0x10000
typedef struct SparsecastVideoSink {
  void* opaque;
  int (*write)(void* opaque, const uint8_t* data, int size);
  int64_t (*seek)(void* opaque, int64_t offset, int whence);
} SparsecastVideoSink;

typedef struct SparsecastVideoParams {
  unsigned width, height, fps;  // checked by the program (check_video_options)
  int h264;                     // 1: H.264 (libx264) in MP4; 0: VP9 (libvpx) in WebM
  int chroma_444;
  int crf;                      // -1: the codec's default
} SparsecastVideoParams;

typedef struct SparsecastVideoApi {
  int abi;  // SPARSECAST_VIDEO_ABI
  // NULL on failure, with the reason in err (at most err_size bytes, NUL-terminated).
  void* (*open)(const SparsecastVideoParams* params, SparsecastVideoSink sink, char* err, size_t err_size);
  // One frame of width x height RGB bytes, rows packed; 0 on success, else -1 and err.
  int (*add_frame)(void* encoder, const uint8_t* rgb, char* err, size_t err_size);
  // Drains the encoder and writes the trailer; 0 on success, else -1 and err.
  int (*finish)(void* encoder, char* err, size_t err_size);
  void (*close)(void* encoder);
} SparsecastVideoApi;

// The module's one exported symbol.
typedef const SparsecastVideoApi* (*SparsecastVideoApiFn)(void);
#define SPARSECAST_VIDEO_API_SYMBOL "sparsecast_video_api"

#ifdef __cplusplus
}
#endif
