// `sparsecast movie` (issue 33): a turntable or a keyframe timeline (scene/timeline.hpp) drawn
// frame by frame through the scene layer and written as MP4/WebM (io/video_writer) or a PNG
// sequence by MovieOutput's thread, so encoding overlaps rendering.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>

#include "app/cli_common.hpp"
#include "app/frame_timing.hpp"
#include "app/movie_output.hpp"
#include "app/report.hpp"
#include "scene/frame_look.hpp"
#include "scene/overlays.hpp"
#include "scene/scene_options.hpp"
#include "scene/scene_renderer.hpp"
#include "scene/timeline.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "util/progress.hpp"

namespace sparsecast::app {
namespace {

struct MovieOptions {
  SceneArgs scene;
  std::string output, timeline;
  std::optional<double> turntable;
  std::optional<long long> frames, scene_of_frame;
  long long fps = 30, crf = -1;
  bool progressive = false;
  std::string chroma = "420";
};

// The frames of one movie: how many, and the look of each over the scene as loaded.
class Frames {
 public:
  Frames(const MovieOptions& o, const Scene& scene) {
    base_.camera = scene.camera;
    if (scene.channels.empty()) base_.tf = scene.tf;
    base_.clip = scene.settings.clip;
    if (o.turntable) {
      degrees_ = *o.turntable;
      count_ = unsigned(*o.frames);
      return;
    }
    timeline_ = read_timeline_file(o.timeline);
    for (const Keyframe& k : timeline_->keys) {
      if (k.look.tf && !scene.channels.empty())
        throw Error("timeline '" + o.timeline + "': transfer_function is for a volume of one channel; this one draws " +
                    std::to_string(scene.channels.size()) + " channels: give their windows (\"channels\")");
      if (k.look.tf && scene.settings.effects.transfer_2d)
        throw Error("timeline '" + o.timeline + "': a 2D transfer function replaces transfer_function");
      for (const ChannelLook& c : k.look.channels.looks) {
        bool drawn = false;
        for (const DrawnChannel& d : scene.channels) drawn = drawn || d.index == c.index;
        if (!drawn)
          throw Error("timeline '" + o.timeline + "': channel " + std::to_string(c.index) +
                      (scene.channels.empty() ? " window: this volume has one channel (give transfer_function)"
                                              : " is not drawn"));
      }
    }
    cameras_ = keyframe_cameras(*timeline_, scene.desc.camera, scene.info, scene.settings);
    // Frames at --fps over the timeline's span, both ends included, unless --frames says.
    const double n = o.frames ? double(*o.frames) : std::floor(timeline_->duration() * double(o.fps) + 0.5) + 1;
    if (!(n >= 1 && n <= double(kMaxFrames)))
      throw Error("the timeline's " + std::to_string(timeline_->duration()) + " s at " + std::to_string(o.fps) +
                  " frames/s are more than " + std::to_string(kMaxFrames) + " frames");
    count_ = unsigned(n);
  }
  unsigned count() const { return count_; }
  FrameLook look(unsigned k) const {
    if (!timeline_) {
      FrameLook l = base_;
      l.camera = turntable_camera(base_.camera, degrees_, k, count_);
      return l;
    }
    return timeline_look(*timeline_, cameras_, frame_time(*timeline_, k, count_), base_);
  }

 private:
  FrameLook base_;
  double degrees_ = 0;
  std::optional<Timeline> timeline_;
  std::vector<std::optional<Camera>> cameras_;
  unsigned count_ = 0;
};

// Frame k's scene, in the scene file's form: `render --scene` of it draws frame k.
void write_frame_scene(const Scene& scene, const SceneRenderer& gpu, long long k, const std::string& path) {
  SceneDesc d = describe(scene, gpu.settings);
  d.description = "frame " + std::to_string(k) + " of a sparsecast movie";
  write_text_file(path, json_text(to_json(d)));
}

void run_movie(const MovieOptions& o) {
  // Everything that needs neither the volume nor the device first.
  if (bool(o.turntable) == !o.timeline.empty())
    throw Error("movie needs one of --turntable DEGREES (with --frames N) or --timeline FILE");
  if (o.turntable && !(std::isfinite(*o.turntable) && std::fabs(*o.turntable) <= 36000))
    throw Error("--turntable must be a finite angle of at most 36000 degrees");
  if (o.turntable && !o.frames) throw Error("--turntable needs --frames N");
  if (o.frames && *o.frames < 1) throw Error("--frames must be at least 1");
  if (o.frames) check_count(uint64_t(*o.frames), kMaxFrames, "--frames");
  if (o.fps < 1 || o.fps > 240) throw Error("--fps must be 1..240, not " + std::to_string(o.fps));
  if (o.crf < -1 || o.crf > 63) throw Error("--crf must be 0..51 (H.264) or 0..63 (VP9), not " + std::to_string(o.crf));
  if (o.output.empty()) throw Error("movie needs -o OUT.mp4, OUT.webm or DIR/%05d.png");
  const SceneDesc desc = o.scene.desc();
  if (o.chroma != "420" && o.chroma != "444") throw Error("--chroma must be 420 or 444, not '" + o.chroma + "'");
  VideoOptions video{desc.width.value_or(512), desc.height.value_or(512), unsigned(o.fps), o.chroma == "444", int(o.crf)};
  VideoCodec codec;
  const bool is_video = video_codec_for(o.output, codec);
  std::vector<std::string> outputs;
  if (o.scene_of_frame) {
    if (*o.scene_of_frame < 0) throw Error("--scene-of-frame must be a frame number from 0");
    outputs.push_back(o.output);
  } else if (is_video) {
    if (!video_available())
      throw Error("writing MP4 or WebM needs FFmpeg (this sparsecast was built without libavcodec); a PNG sequence "
                  "(-o DIR/%05d.png) works without it");
    check_video_options(codec, video);
    if (output_kind(o.output) != OutputKind::kFile)
      throw Error("a video is written to a regular file (its muxer seeks), not '" + o.output + "'");
    outputs.push_back(o.output);
  } else if (is_png_pattern(o.output)) {
    check_png_pattern(o.output);
    const std::filesystem::path folder = std::filesystem::path(o.output).parent_path();
    const std::string dir = folder.empty() ? "." : folder.string();
    if (!std::filesystem::is_directory(dir)) throw Error("PNG sequence: folder '" + dir + "' does not exist");
    if (::access(dir.c_str(), W_OK) != 0) throw Error("PNG sequence: folder '" + dir + "' is not writable");
    outputs.push_back(frame_name(o.output, 0));
  } else {
    throw Error("movie writes OUT.mp4 (H.264), OUT.webm (VP9) or a PNG sequence like DIR/%05d.png, not '" + o.output +
                "'");
  }
  if (!o.timeline.empty()) (void)read_timeline_file(o.timeline);  // a bad timeline fails before the volume loads

  Scene scene = load_scene(desc, outputs);
  Frames frames(o, scene);
  if (o.scene_of_frame && *o.scene_of_frame >= (long long)frames.count())
    throw Error("--scene-of-frame " + std::to_string(*o.scene_of_frame) + ": the movie has " +
                std::to_string(frames.count()) + " frames");
  if (o.progressive && !scene.sparse) throw Error("--progressive streams a brick file with sparse residency");
  std::unique_ptr<MovieOutput> out;
  if (!o.scene_of_frame) out = std::make_unique<MovieOutput>(o.output, video);  // the file opens before the work
  SceneRenderer gpu(scene);
  if (o.scene_of_frame) {
    apply_look(scene, gpu, gpu.settings, frames.look(unsigned(*o.scene_of_frame)));
    gpu.rays = gpu.rays_for(scene.camera, gpu.settings.width, gpu.settings.height);
    write_frame_scene(scene, gpu, *o.scene_of_frame, o.output);
    std::printf("wrote %s (the scene of frame %lld of %u)\n", o.output.c_str(), *o.scene_of_frame, frames.count());
    return;
  }

  const unsigned n = frames.count();
  ProgressLine progress("movie", double(n), {.tenths = true, .delay_s = 1.0, .unit = "frames", .rate_scale = 1.0,
                                             .rate_unit = "frames/s"});
  const auto t0 = std::chrono::steady_clock::now();
  double render_s = 0, paging_s = 0;
  uint64_t failed = 0;
  for (unsigned k = 0; k < n; ++k) {
    const auto tf0 = std::chrono::steady_clock::now();
    apply_look(scene, gpu, gpu.settings, frames.look(k));
    gpu.rays = gpu.rays_for(scene.camera, gpu.settings.width, gpu.settings.height);
    if (gpu.streams()) {
      // Full quality: every brick the frame needs resident before it is drawn (the maps rebuilt by
      // the last pump). --progressive: what is resident now, as the viewer draws it.
      if (o.progressive) gpu.pump_interactive(false, false);
      else gpu.stream->finish();
      failed = gpu.stream->progress().bricks_failed;
    }
    const auto tf1 = std::chrono::steady_clock::now();
    ImageRGBA image = gpu.renderer.render(gpu.rays, gpu.settings);
    draw_overlays(image, 0, 0, overlay_inputs(scene, gpu.settings));  // the frame's camera and tables
    const auto tf2 = std::chrono::steady_clock::now();
    paging_s += std::chrono::duration<double>(tf1 - tf0).count();
    render_s += std::chrono::duration<double>(tf2 - tf1).count();
    out->push(std::move(image));
    progress.update(k + 1, n);
  }
  out->finish();
  progress.finish();
  if (gpu.streams()) warn_failed_bricks(failed, gpu.stream->first_error());
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("wrote %s: %u frames %ux%u at %lld frames/s; %.2f s (%.1f frames/s): frames drawn %.2f s, looks and "
              "paging %.2f s, encoder busy %.2f s, waited for it %.2f s\n",
              o.output.c_str(), n, gpu.settings.width, gpu.settings.height, o.fps, wall, n / wall, render_s, paging_s,
              out->writer_busy_s(), out->waited_s());
}

}  // namespace

void add_movie_command(CLI::App& app) {
  auto o = std::make_shared<MovieOptions>();
  CLI::App* cmd = app.add_subcommand("movie", "Render a turntable or a keyframe timeline to MP4, WebM or PNGs");
  add_scene_options(*cmd, o->scene);
  cmd->add_option("-o,--output", o->output, "OUT.mp4 (H.264), OUT.webm (VP9) or a PNG sequence DIR/%05d.png");
  cmd->add_option("--turntable", o->turntable, "Turn the camera DEGREES about the scene's up axis (with --frames)");
  cmd->add_option("--frames", o->frames, "Number of frames (a timeline: default its span at --fps, both ends)");
  cmd->add_option("--timeline", o->timeline, "Keyframe timeline JSON (docs/usage.md)");
  cmd->add_option("--fps", o->fps, "Frames per second (default 30)");
  cmd->add_option("--crf", o->crf, "Constant quality: H.264 0..51 (default 16), VP9 0..63 (default 15); lower is better");
  cmd->add_option("--chroma", o->chroma,
                  "Video colour: 420 (default, plays everywhere) or 444 (every pixel's colour; H.264 High 4:4:4, VP9 profile 1)");
  cmd->add_flag("--progressive", o->progressive,
                "A streamed brick file: draw each frame with what is resident (as the viewer), not at full quality");
  cmd->add_option("--scene-of-frame", o->scene_of_frame,
                  "Write frame K's scene (JSON, for render --scene) to -o instead of the movie");
  cmd->callback([o] { run_movie(*o); });
}

}  // namespace sparsecast::app
