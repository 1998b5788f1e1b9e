#pragma once
// The in-place index of an OME-Zarr group or Zarr array (issue 29 item 2; formats/scv.md,
// "In-place indexes"): a .scv file whose levels that the Zarr store holds are "external" -- their
// brick entries (min, max, CRC of the voxels, the chunk's stored size) and block summaries are in
// the index, their voxels stay in the store -- and whose coarser levels, below the store's
// coarsest, are stored bricks as convert makes them. ScvReader reads it like any brick file, so
// the streaming engine, info and the viewer draw the Zarr data where it lies.
#include <cstdint>
#include <functional>
#include <optional>
#include <string>

namespace sparsecast {

// The dataset as an index names it: an absolute, normalised path of the group (array) directory,
// or the URL without a trailing '/' (a metadata file's name is taken as its directory).
std::string dataset_location(const std::string& data);
// Where the index of `data` goes: beside it, DATA/.sparsecast-index.scv, when the data is a local
// directory that this process may write (and not `cache`); else the cache directory
// ($XDG_CACHE_HOME/sparsecast, default ~/.cache/sparsecast), named by a 64-bit FNV-1a hash of
// dataset_location (URLs always there).
std::string index_path_for(const std::string& data, bool cache = false);
std::string cache_index_path(const std::string& location);

struct IndexBuild {
  std::string path;
  uint32_t levels = 0, external_levels = 0;
  uint64_t index_bytes = 0, data_bytes = 0;  // data: the external levels' voxel bytes
  double seconds = 0;
};

// Builds the index of `data` into `output` (temporary + rename). Each of the store's levels that
// halves the one before (ceil(d / 2), as a brick file's pyramid) and whose chunks hold whole
// bricks is an external level, read a chunk row at a time and summarised by convert's LevelBuilder
// (bands in parallel, TBB; level 0 on this thread while a second one reads the coarser store
// levels and makes the levels below them); the first that does not end the store's levels used
// (a note says so), and the levels below it are made from it by 2x2x2 means and stored. `progress`: util/progress's
// line (a rate). Throws Error when level 0 cannot be streamed in place (sharded, chunks that are
// not multiples of the brick shape, several channels), naming what to do instead.
IndexBuild build_zarr_index(const std::string& data, const std::string& output, bool progress = true);

// A fresh index of `data` (read-only use by render, view, stream): the one at index_path_for(data)
// when it opens and matches the data, else built there first, with one line on stderr saying
// why (absent, stale, unreadable) and where it went. `beside`: work that needs no index (a
// command's device creation), run on another thread while an index is built, and joined before
// this returns (or throws); not run when the index is fresh. Its exceptions are dropped: it is
// to leave its result for the caller to find, or nothing (the caller then does the work itself).
std::string ensure_zarr_index(const std::string& data, const std::function<void()>& beside = {});

// What `info DATA` says of the in-place index: its path and "fresh", "stale: ..." or "absent".
std::pair<std::string, std::string> zarr_index_state(const std::string& data);

}  // namespace sparsecast
