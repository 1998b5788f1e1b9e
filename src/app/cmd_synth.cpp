#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <memory>

#include "app/cli_common.hpp"
#include "util/error.hpp"
#include "util/atomic_file.hpp"
#include "core/synth.hpp"

namespace sparsecast::app {
namespace {

struct SynthCliOptions {
  std::string output, shape = "shells", dims = "256x256x256", type = "uint8";
  uint64_t seed = 1;
  double occupancy = 0.05;
};

void run_synth(const SynthCliOptions& o) {
  SynthOptions options;
  options.shape = parse_synth_shape(o.shape);
  options.dims = parse_dims(o.dims);
  options.type = parse_voxel_type(o.type);
  options.seed = o.seed;
  options.occupancy = o.occupancy;
  if (o.output.empty()) throw Error("synth needs -o OUTPUT.raw");
  check_output(o.output);  // before the work: a directory refused, a device or "-" streamed
  const bool tty = ::isatty(STDERR_FILENO);
  const auto start = std::chrono::steady_clock::now();
  uint32_t last_percent = 101;
  synth_to_raw(options, o.output, [&](uint32_t z_done) {
    const uint32_t percent = uint32_t(uint64_t(z_done) * 100 / options.dims[2]);
    if (tty && percent != last_percent) {
      std::fprintf(stderr, "\rsynth: %3u%%", percent);
      last_percent = percent;
    }
  });
  if (tty) std::fprintf(stderr, "\n");
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  VolumeInfo info{options.dims, options.type};
  std::printf("wrote %s (%s %s, %.1f MiB, %.2f s)\n", o.output.c_str(),
              format_dims(options.dims).c_str(), std::string(voxel_type_name(options.type)).c_str(),
              info.byte_size() / 1048576.0, seconds);
}

}  // namespace

void add_synth_command(CLI::App& app) {
  auto o = std::make_shared<SynthCliOptions>();
  CLI::App* cmd = app.add_subcommand("synth", "Write a deterministic synthetic volume as raw, slab by slab");
  cmd->add_option("-o,--output", o->output, "Output raw file")->required();
  cmd->add_option("--shape", o->shape, "shells | blobs | noise | heart")->capture_default_str();
  cmd->add_option("--dims", o->dims, "Dimensions WxHxD")->capture_default_str();
  cmd->add_option("--type", o->type, "uint8 | uint16 | int16 | float32")->capture_default_str();
  cmd->add_option("--seed", o->seed, "Random seed")->capture_default_str();
  cmd->add_option("--occupancy", o->occupancy, "blobs: target fraction of non-zero voxels")->capture_default_str();
  cmd->callback([o] { run_synth(*o); });
}

}  // namespace sparsecast::app
