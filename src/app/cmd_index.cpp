// `index DATA [-o INDEX] [--cache]`: builds the in-place index of an OME-Zarr group or Zarr array
// (convert/zarr_index.hpp), with the progress line, and says where it went, how large it is and
// how long it took.
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "app/cli_common.hpp"
#include "convert/zarr_index.hpp"
#include "io/slab_source.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"

namespace sparsecast::app {
namespace {

struct IndexCli {
  std::string input, output;
  bool cache = false;
};

void run_index(const IndexCli& o) {
  if (!is_zarr_path(o.input))
    throw Error("index reads OME-Zarr groups and Zarr arrays (a directory with .zarray, .zattrs or zarr.json, or a "
                "URL); '" + o.input + "' is not one (other inputs: sparsecast convert)");
  std::string out = o.output.empty() ? index_path_for(o.input, o.cache) : o.output;
  if (o.output.empty()) {
    std::error_code ec;
    std::filesystem::create_directories(std::filesystem::path(out).parent_path(), ec);
    if (ec) throw Error("cannot create '" + std::filesystem::path(out).parent_path().string() + "': " + ec.message());
  }
  check_output(out, {.inputs = {}});
  const IndexBuild b = build_zarr_index(o.input, out, true);
  std::printf("index: %s: %u levels (%u in place), %.1f KiB for %.1f MiB of data (%.3f %%), %.2f s\n", b.path.c_str(),
              b.levels, b.external_levels, b.index_bytes / 1024.0, b.data_bytes / 1048576.0,
              b.data_bytes ? 100.0 * b.index_bytes / b.data_bytes : 0.0, b.seconds);
}

}  // namespace

void add_index_command(CLI::App& app) {
  auto i = std::make_shared<IndexCli>();
  CLI::App* cmd = app.add_subcommand(
      "index", "Build the in-place index of an OME-Zarr group or Zarr array (value ranges per brick and block), so that "
               "render, view, stream and info stream it where it lies");
  cmd->add_option("input", i->input, "OME-Zarr group or Zarr array: a directory or an http(s) URL")->required();
  cmd->add_option("-o,--output", i->output,
                  "Index file (default: DATA/.sparsecast-index.scv when DATA is writable, else "
                  "$XDG_CACHE_HOME/sparsecast/HASH.scv; a URL's always there)");
  cmd->add_flag("--cache", i->cache, "Put the index in the cache directory even when DATA is writable");
  cmd->callback([i] { run_index(*i); });
}

}  // namespace sparsecast::app
