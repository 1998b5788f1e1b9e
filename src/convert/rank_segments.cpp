// rank_segments.hpp: placement of a rank's segments and their copy into the shared file.
#include "convert/rank_segments.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "io/scv_format.hpp"
#include "util/error.hpp"
#include "util/mpi.hpp"

namespace sparsecast::convert_detail {

std::vector<Segment> segments_of(const Output& out) {
  std::vector<Segment> segs;
  for (const Output::Mark& m : out.marks()) {
    if (!segs.empty() && segs.back().key == m.key) continue;  // two deferred chunks: one piece
    if (!segs.empty()) segs.back().size = m.offset - segs.back().spool;
    segs.push_back({m.key, m.offset, 0, 0});
  }
  if (!segs.empty()) segs.back().size = out.offset() - segs.back().spool;
  return segs;
}

uint64_t place(std::vector<Segment>& mine) {
  std::vector<uint8_t> list(mine.size() * 16);
  for (size_t i = 0; i < mine.size(); ++i) {
    std::memcpy(&list[i * 16], &mine[i].key, 8);
    std::memcpy(&list[i * 16 + 8], &mine[i].size, 8);
  }
  const std::vector<std::vector<uint8_t>> all = mpi::allgather(list);
  struct Entry {
    uint64_t key, size;
    int rank;
    size_t index;
  };
  std::vector<Entry> entries;
  for (int r = 0; r < int(all.size()); ++r) {
    if (all[r].size() % 16) throw Error("internal error: a short segment list from a rank");
    for (size_t i = 0; i * 16 < all[r].size(); ++i) {
      Entry e{0, 0, r, i};
      std::memcpy(&e.key, &all[r][i * 16], 8);
      std::memcpy(&e.size, &all[r][i * 16 + 8], 8);
      entries.push_back(e);
    }
  }
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) { return a.key < b.key; });
  uint64_t at = scv::kHeaderBytes;
  for (size_t i = 0; i < entries.size(); ++i) {
    if (i && entries[i].key == entries[i - 1].key) throw Error("internal error: two ranks wrote one piece of the file");
    if (entries[i].rank == mpi::rank()) mine[entries[i].index].global = at;
    at += entries[i].size;
  }
  return at;
}

uint64_t global_offset(const std::vector<Segment>& segs, uint64_t offset) {
  auto it = std::upper_bound(segs.begin(), segs.end(), offset, [](uint64_t o, const Segment& s) { return o < s.spool; });
  if (it == segs.begin() || offset >= std::prev(it)->spool + std::prev(it)->size)
    throw Error("internal error: an entry outside every segment");
  --it;
  return it->global + (offset - it->spool);
}

RankFile::RankFile(const std::string& path) : path_(path) {
  fd_ = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd_ < 0) throw Error("cannot open '" + path + "' for writing: " + std::strerror(errno));
}

RankFile::~RankFile() {
  if (fd_ >= 0) ::close(fd_);
}

namespace {
[[noreturn]] void write_failed(const std::string& path, int err) {
  throw Error("writing '" + path + "' failed: " + std::strerror(err));
}
}  // namespace

void RankFile::write_at(uint64_t offset, const void* data, size_t bytes) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t done = 0; done < bytes;) {
    const ssize_t n = ::pwrite(fd_, p + done, bytes - done, off_t(offset + done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) write_failed(path_, n < 0 ? errno : ENOSPC);  // 0: nothing more fits
    done += size_t(n);
  }
}

void RankFile::copy_segments(int spool, const std::string& spool_name, const std::vector<Segment>& segs) {
  bool kernel = true;  // copy_file_range, until a file system refuses it
  std::vector<uint8_t> buffer;
  for (const Segment& s : segs)
    for (uint64_t done = 0; done < s.size;) {
      const size_t want = size_t(std::min<uint64_t>(uint64_t(1) << 30, s.size - done));
      if (kernel) {
        loff_t in = loff_t(s.spool + done), out = loff_t(s.global + done);
        const ssize_t n = ::copy_file_range(spool, &in, fd_, &out, want, 0);
        if (n > 0) {
          done += uint64_t(n);
          continue;
        }
        if (n < 0 && errno == EINTR) continue;
        if (n == 0) throw Error("cannot read back '" + spool_name + "': short file");
        // Not supported between these files (older kernels, some file systems): copy by hand.
        if (n < 0 && (errno == EXDEV || errno == EINVAL || errno == ENOSYS || errno == EOPNOTSUPP)) {
          kernel = false;
          continue;
        }
        if (n < 0 && errno != ENOSPC && errno != EIO && errno != EDQUOT) {
          const int err = errno;
          throw Error("cannot copy from '" + spool_name + "' into '" + path_ + "': " + std::strerror(err));
        }
        write_failed(path_, errno);
      }
      if (buffer.empty()) buffer.resize(size_t(8) << 20);
      const size_t n = std::min(want, buffer.size());
      const ssize_t got = ::pread(spool, buffer.data(), n, off_t(s.spool + done));
      if (got < 0 && errno == EINTR) continue;
      if (got <= 0) throw Error("cannot read back '" + spool_name + "': " + (got < 0 ? std::strerror(errno) : "short file"));
      write_at(s.global + done, buffer.data(), size_t(got));
      done += uint64_t(got);
    }
}

void RankFile::close() {
  const int fd = fd_;
  fd_ = -1;
  if (::close(fd) != 0) write_failed(path_, errno);  // NFS: a write error may come only now
}

}  // namespace sparsecast::convert_detail
