#pragma once
// PageSlots: which slot of a sparse image's page pool each page is bound to, chosen so that
// neighbouring pages get neighbouring slots of one block of device memory wherever the free
// slots allow. On lavapipe that is what keeps the process within vm.max_map_count: every bound
// page is mmapped into the image's reservation on its own (MAP_FIXED of the memory's file at the
// slot's offset), and the kernel merges neighbouring mappings only where the addresses and the
// file offsets both run on (SparseImage, docs/architecture.md "Platform limits"). No Vulkan here.
#include <cstddef>
#include <cstdint>
#include <map>
#include <set>
#include <utility>
#include <vector>

namespace sparsecast::gpu {

class PageSlots {
 public:
  // Adds a block of n consecutive slots (one allocation of n pages); returns its first slot.
  int32_t add_block(uint32_t n);
  size_t slots() const { return block_of_.size(); }
  size_t free_slots() const { return free_; }
  uint32_t block_of(int32_t slot) const { return block_of_[size_t(slot)]; }
  uint32_t offset_in_block(int32_t slot) const { return uint32_t(slot - block_first_[block_of_[size_t(slot)]]); }
  bool is_free(int32_t slot) const;
  // Slots a and b = a + 1 lie next to each other in one block.
  bool adjacent(int32_t a, int32_t b) const {
    return a >= 0 && b == a + 1 && size_t(b) < block_of_.size() && block_of_[size_t(a)] == block_of_[size_t(b)];
  }

  // Takes slots for a run of n pages that are neighbours in the image's address order, appended
  // to `out` in the run's order (n <= free_slots()). `before`: the slot of the page just before
  // the run where that page is bound (else -1), `after` likewise for the page just after it.
  // In order of preference: the slots that continue `before` (or, failing that, end just before
  // `after`), then the smallest free run that holds the rest whole, then the largest free runs.
  void take_run(uint32_t n, int32_t before, int32_t after, std::vector<int32_t>& out);
  void release(int32_t slot);

 private:
  void insert_free(int32_t start, int32_t length);  // a maximal free run
  void erase_free(std::map<int32_t, int32_t>::iterator it);
  // Takes `length` slots from the free run at `it`, starting at `from` (inside it).
  void take_from(std::map<int32_t, int32_t>::iterator it, int32_t from, int32_t length, std::vector<int32_t>& out);
  // Takes as many free slots as possible (<= n) that continue slot `s` upwards.
  uint32_t continue_after(int32_t s, uint32_t n, std::vector<int32_t>& out);

  std::vector<uint32_t> block_of_;    // per slot
  std::vector<int32_t> block_first_;  // per block
  std::map<int32_t, int32_t> runs_;   // free runs, start -> length, never across blocks
  std::set<std::pair<int32_t, int32_t>> by_length_;  // (length, start) of the same runs
  size_t free_ = 0;
};

}  // namespace sparsecast::gpu
