#include "convert/index_spill.hpp"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>

#include "util/error.hpp"

namespace sparsecast::convert_detail {

IndexSpill::IndexSpill() {
  const char* tmp = std::getenv("TMPDIR");
  dir_ = tmp && *tmp ? tmp : "/tmp";
  std::string name = dir_ + "/sparsecast-index-XXXXXX";
  fd_ = ::mkstemp(name.data());
  if (fd_ < 0) throw Error("cannot make the brick index's temporary file in '" + dir_ + "': " + std::strerror(errno));
  ::unlink(name.c_str());  // gone when closed, whatever ends the process
}

IndexSpill::~IndexSpill() {
  if (fd_ >= 0) ::close(fd_);
}

void IndexSpill::append(uint32_t channel, uint32_t level, const scv::BrickEntry* entries, size_t n) {
  if (!n) return;
  buffer_.resize(n * scv::kBrickEntryBytes);
  uint64_t empty = 0;
  for (size_t i = 0; i < n; ++i) {
    scv::encode_brick_entry(entries[i], &buffer_[i * scv::kBrickEntryBytes]);
    empty += entries[i].bytes == 0;
  }
  for (size_t done = 0; done < buffer_.size();) {
    const ssize_t w = ::pwrite(fd_, buffer_.data() + done, buffer_.size() - done, off_t(size_ + done));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0)
      throw Error("writing the brick index's temporary file in '" + dir_ + "' failed: " +
                  (w < 0 ? std::strerror(errno) : "no space"));
    done += size_t(w);
  }
  if (!runs_.empty() && runs_.back().channel == channel && runs_.back().level == level &&
      runs_.back().at + runs_.back().count * scv::kBrickEntryBytes == size_) {
    runs_.back().count += n;
    runs_.back().empty += empty;
  } else {
    runs_.push_back(Run{channel, level, size_, n, empty});
  }
  size_ += buffer_.size();
}

uint64_t IndexSpill::copy(uint32_t channel, uint32_t level,
                          const std::function<void(const void*, size_t)>& write) const {
  constexpr size_t kPiece = size_t(4) << 20;
  std::vector<uint8_t> piece(kPiece);
  uint64_t handed = 0;
  for (const Run& r : runs_) {
    if (r.channel != channel || r.level != level) continue;
    const uint64_t end = r.at + r.count * scv::kBrickEntryBytes;
    for (uint64_t at = r.at; at < end;) {
      const size_t want = size_t(std::min<uint64_t>(kPiece, end - at));
      const ssize_t got = ::pread(fd_, piece.data(), want, off_t(at));
      if (got < 0 && errno == EINTR) continue;
      if (got <= 0)
        throw Error("reading the brick index's temporary file in '" + dir_ + "' failed: " +
                    (got < 0 ? std::strerror(errno) : "short read"));
      write(piece.data(), size_t(got));
      at += uint64_t(got);
      handed += uint64_t(got);
    }
  }
  return handed;
}

uint64_t IndexSpill::entries(uint32_t channel, uint32_t level) const {
  uint64_t n = 0;
  for (const Run& r : runs_)
    if (r.channel == channel && r.level == level) n += r.count;
  return n;
}

uint64_t IndexSpill::empty(uint32_t channel, uint32_t level) const {
  uint64_t n = 0;
  for (const Run& r : runs_)
    if (r.channel == channel && r.level == level) n += r.empty;
  return n;
}

}  // namespace sparsecast::convert_detail
