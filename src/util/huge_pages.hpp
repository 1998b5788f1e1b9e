#pragma once
// Large host arrays touched once per volume (block ranges, host-built maps) backed by
// transparent huge pages where the kernel offers them on request
// (/sys/kernel/mm/transparent_hugepage/enabled = madvise, Debian's default). On the VMs this
// project runs on a 4 KiB page fault costs ~14 us, so the 65 MB of maps of a 13 M-block grid
// took ~0.4 s of faults at upload; 2 MiB pages take 512 times fewer. Purely a hint: where the
// kernel declines, the array is the same, only slower to fault in.
#include <sys/mman.h>

#include <cstdint>
#include <vector>

namespace sparsecast {

// v = n copies of value, its storage advised for huge pages before it is first touched.
template <class T>
void assign_huge(std::vector<T>& v, size_t n, const T& value) {
  constexpr uintptr_t kHuge = uintptr_t(2) << 20;
  if (n * sizeof(T) >= 2 * kHuge && v.capacity() < n) {
    std::vector<T>().swap(v);
    v.reserve(n);  // allocated (mmap'd by malloc at this size), not yet touched
    const uintptr_t begin = (reinterpret_cast<uintptr_t>(v.data()) + kHuge - 1) & ~(kHuge - 1);
    const uintptr_t end = (reinterpret_cast<uintptr_t>(v.data()) + n * sizeof(T)) & ~(kHuge - 1);
    if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
  }
  v.assign(n, value);
}

}  // namespace sparsecast
