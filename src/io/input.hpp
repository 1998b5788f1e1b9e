#pragma once
// The input of every command (issue 29): a brick file (.scv), or any volume `convert` reads, the
// reader chosen by content (open_slab_source, slab_source.hpp, the one rule). A volume that is not
// a brick file is read whole into memory, every channel, when it fits; what does not fit is
// refused with a line saying to convert it (a brick file streams).
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/channel.hpp"
#include "core/volume.hpp"
#include "io/raw_volume.hpp"
#include "io/slab_source.hpp"

namespace sparsecast {

// The most bytes of voxels (every channel) read whole by default: half this machine's memory
// (the device's copy and the maps need about as much again on a CPU device).
uint64_t default_dense_limit();

// Every channel of an input, read whole.
struct DenseInput {
  std::vector<DenseVolume> channels;    // channel 0, 1, ...: one for a single-channel input
  std::vector<ChannelDisplay> display;  // what the file says of each (SlabSource::channel_display)
  std::string description;              // channel 0's SlabSource::description
  nlohmann::json metadata;              // channel 0's SlabSource::metadata (convert's "source_metadata")
};

// The voxels of every channel of `source` (channel 0, opened with `options`), checked against
// `limit_bytes` before any is read: over it, an Error naming the size, the limit (`limit_what`,
// e.g. "--budget 64 MiB") and the convert command that makes a brick file of it.
uint64_t check_dense_fits(const SlabSource& source, const std::string& path, uint64_t limit_bytes,
                          const std::string& limit_what);

// Reads `path` (any format but .scv; `options` as for open_slab_source, channel unset) whole, each
// of its channels, after check_dense_fits. Sources that read rows (raw, raw NRRD, plain NIfTI,
// large TIFF pages) are read by slices on every thread; the others slab by slab (Zarr decodes each
// chunk row in parallel itself). A load over a second shows convert's progress line ("load").
DenseInput load_dense_input(const std::string& path, const RawReadOptions& options, uint64_t limit_bytes,
                            const std::string& limit_what);

// One source read whole (x fastest), slabs of about 64 MiB; `progress(done, total)` in bytes after each.
DenseVolume read_whole(SlabSource& source, const std::function<void(uint64_t, uint64_t)>& progress = {});

// "sparsecast convert PATH -o NAME.scv": the command that makes a brick file of `path`, named
// after it without its volume extensions.
std::string convert_command(const std::string& path);

// Returns if `path` is a brick file; otherwise throws the reader's own error for an input that
// cannot be opened, or else "`what` needs a brick file (.scv), and PATH is ...: convert it first".
void require_brick_file(const std::string& path, const std::string& what);

// "12.0 GiB", "640 KiB": a byte count for messages.
std::string format_bytes(uint64_t bytes);

}  // namespace sparsecast
