#pragma once
// The distributed convert: `mpirun -np N sparsecast convert IN -o OUT.scv` (docs/mpi.md).
#include <cstdint>
#include <vector>

#include "convert/brick_converter.hpp"

namespace sparsecast {

// What one rank did (--stats), with its seconds by phase (every channel's summed): its own slabs
// (levels 0..K), of which `reading` in the input's reads (summed over the threads that read);
// `meeting`: the open layers handed over, the top levels (rank 0) or the wait for them, the
// writer's queue drained; `placing`: the segments' offsets (allgather) and their copy into the
// file; `finishing`: the indexes, directory and header (rank 0), the barrier and the rename.
struct RankFigures {
  uint64_t bytes_read = 0, bricks_written = 0, slices = 0;
  double seconds = 0;
  uint32_t threads = 0;
  double slabs = 0, reading = 0, meeting = 0, placing = 0, finishing = 0;
};

// Every rank of the job calls it with the same inputs (any number of channels, one after the
// other). The ranks take runs of level-0 slabs (brick layers) aligned to 2^K slabs, so that levels
// 0..K of a run are built by its rank alone; each reads only its run. Block layers where two runs
// meet are finished by the later rank with the earlier one's partial (min, max); levels above K
// are built by rank 0 from the level-K+1 slices the ranks send it. Each rank spools its pieces,
// tagged with where the one-process convert writes them (segment_key); their offsets follow from
// every rank's list (allgather), each rank copies its pieces into one temporary file
// (copy_file_range, rank_segments.hpp), rank 0 writes indexes, directory and header and renames
// it. The file is the one-process convert's, byte for byte (SOURCE_DATE_EPOCH fixes "created").
// Progress: rank 0's options.progress sees every rank's slices. Returns the stats on rank 0
// (others: zeros) and, on rank 0, every rank's figures in `figures`.
ConvertStats convert_channels_to_scv_ranks(const ChannelInputs& inputs, const std::string& output,
                                           const ConvertOptions& options, std::vector<RankFigures>* figures);

}  // namespace sparsecast
