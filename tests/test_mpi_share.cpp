// mpi::fair_share: the default threads per rank from the local ranks' CPU masks.
#include <gtest/gtest.h>
#include <sched.h>

#include <cstdint>
#include <vector>

#include "util/mpi.hpp"

namespace {

using sparsecast::mpi::fair_share;

// A mask of CPUs [first, first + count).
std::vector<uint8_t> cpus(int first, int count) {
  std::vector<uint8_t> m(size_t(first + count + 7) / 8, 0);
  for (int i = first; i < first + count; ++i) m[size_t(i) / 8] |= uint8_t(1u << (i % 8));
  return m;
}

TEST(MpiShare, UnboundRanksSplitTheCores) {
  // mpirun --bind-to none: every rank may use every CPU.
  EXPECT_EQ(fair_share({cpus(0, 2), cpus(0, 2)}, 0), 1);
  EXPECT_EQ(fair_share({cpus(0, 2), cpus(0, 2)}, 1), 1);
  EXPECT_EQ(fair_share({cpus(0, 32), cpus(0, 32), cpus(0, 32), cpus(0, 32)}, 2), 8);
  EXPECT_EQ(fair_share({cpus(0, 3), cpus(0, 3)}, 0), 1);  // 1.5 rounds down: never oversubscribed
  EXPECT_EQ(fair_share({cpus(0, 24), cpus(0, 24), cpus(0, 24)}, 1), 8);  // 3 x 1/3 per CPU sums to a whole 8
}

TEST(MpiShare, BoundRanksKeepTheirOwnCores) {
  // mpirun --bind-to socket on 2 x 8 cores: each rank its own 8, not 8 / 2.
  EXPECT_EQ(fair_share({cpus(0, 8), cpus(8, 8)}, 0), 8);
  EXPECT_EQ(fair_share({cpus(0, 8), cpus(8, 8)}, 1), 8);
  // CPUs past the first 1024 (masks of different lengths).
  EXPECT_EQ(fair_share({cpus(0, 4), cpus(1100, 4)}, 1), 4);
}

TEST(MpiShare, OverlappingMasksShareWhatTheyHaveInCommon) {
  // Rank 0 alone on CPUs 0-3, both on 4-7: rank 0 gets 4 + 4/2, rank 1 4/2.
  EXPECT_EQ(fair_share({cpus(0, 8), cpus(4, 4)}, 0), 6);
  EXPECT_EQ(fair_share({cpus(0, 8), cpus(4, 4)}, 1), 2);
}

TEST(MpiShare, MoreRanksThanCoresStillGetOneThread) {
  EXPECT_EQ(fair_share({cpus(0, 2), cpus(0, 2), cpus(0, 2), cpus(0, 2)}, 3), 1);
  EXPECT_EQ(fair_share({cpus(0, 1)}, 5), 1);  // no such rank: one thread
}

TEST(MpiShare, OneProcessTakesItsMask) {
  EXPECT_EQ(fair_share({cpus(0, 16)}, 0), 16);
  // No MPI here: this process's CPUs (sched_getaffinity), as taskset or a container's limit sets them.
  cpu_set_t set;
  CPU_ZERO(&set);
  ASSERT_EQ(sched_getaffinity(0, sizeof set, &set), 0);
  EXPECT_EQ(sparsecast::mpi::default_threads(), CPU_COUNT(&set));
}

}  // namespace
