#include "gpu/page_slots.hpp"

#include <algorithm>
#include <climits>
#include <iterator>

#include "util/error.hpp"

namespace sparsecast::gpu {

int32_t PageSlots::add_block(uint32_t n) {
  const int32_t first = int32_t(block_of_.size());
  const uint32_t block = uint32_t(block_first_.size());
  block_first_.push_back(first);
  block_of_.insert(block_of_.end(), n, block);
  if (n) insert_free(first, int32_t(n));
  free_ += n;
  return first;
}

bool PageSlots::is_free(int32_t slot) const {
  auto it = runs_.upper_bound(slot);
  if (it == runs_.begin()) return false;
  --it;
  return slot < it->first + it->second;
}

void PageSlots::insert_free(int32_t start, int32_t length) {
  runs_.emplace(start, length);
  by_length_.emplace(length, start);
}

void PageSlots::erase_free(std::map<int32_t, int32_t>::iterator it) {
  by_length_.erase({it->second, it->first});
  runs_.erase(it);
}

void PageSlots::take_from(std::map<int32_t, int32_t>::iterator it, int32_t from, int32_t length,
                          std::vector<int32_t>& out) {
  const int32_t start = it->first, end = it->first + it->second;
  erase_free(it);
  if (from > start) insert_free(start, from - start);
  if (from + length < end) insert_free(from + length, end - from - length);
  for (int32_t s = from; s < from + length; ++s) out.push_back(s);
  free_ -= size_t(length);
}

uint32_t PageSlots::continue_after(int32_t s, uint32_t n, std::vector<int32_t>& out) {
  if (!adjacent(s, s + 1)) return 0;
  auto it = runs_.find(s + 1);  // a free slot right after a taken one starts a free run
  if (it == runs_.end()) return 0;
  const uint32_t k = std::min<uint32_t>(n, uint32_t(it->second));
  take_from(it, s + 1, int32_t(k), out);
  return k;
}

void PageSlots::take_run(uint32_t n, int32_t before, int32_t after, std::vector<int32_t>& out) {
  if (n > free_) throw Error("internal error: page pool has fewer free slots than the bind needs");
  if (before >= 0) n -= continue_after(before, n, out);
  if (n == 0) return;
  // The rest ends right before `after`'s slot: the run then joins it.
  if (after > 0 && adjacent(after - 1, after)) {
    auto it = runs_.upper_bound(after - 1);
    if (it != runs_.begin()) {
      --it;
      if (it->first + it->second == after && it->second >= int32_t(n)) {
        take_from(it, after - int32_t(n), int32_t(n), out);
        return;
      }
    }
  }
  while (n > 0) {
    // The smallest free run that holds the rest whole (its start, so the remainder stays one
    // run), else the largest, filled, and on to the next.
    auto fit = by_length_.lower_bound({int32_t(n), INT32_MIN});
    if (fit == by_length_.end()) fit = std::prev(by_length_.end());
    const int32_t start = fit->second;
    const uint32_t k = std::min<uint32_t>(n, uint32_t(fit->first));
    take_from(runs_.find(start), start, int32_t(k), out);
    n -= k;
  }
}

void PageSlots::release(int32_t slot) {
  if (slot < 0 || size_t(slot) >= block_of_.size() || is_free(slot))
    throw Error("internal error: page slot released twice or never taken");
  int32_t start = slot, length = 1;
  auto next = runs_.find(slot + 1);
  if (next != runs_.end() && adjacent(slot, slot + 1)) {
    length += next->second;
    erase_free(next);
  }
  auto it = runs_.lower_bound(slot);
  if (it != runs_.begin()) {
    auto prev = std::prev(it);
    if (prev->first + prev->second == slot && adjacent(slot - 1, slot)) {
      start = prev->first;
      length += prev->second;
      erase_free(prev);
    }
  }
  insert_free(start, length);
  ++free_;
}

}  // namespace sparsecast::gpu
