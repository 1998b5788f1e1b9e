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

LevelPart part_of(uint32_t channel, uint32_t l, const LevelBuilder& b) {
  LevelPart p;
  p.channel = channel, p.level = l;
  p.record = b.level();
  p.range = b.value_range();
  const size_t per_layer = size_t(p.record.bricks[0]) * p.record.bricks[1];
  const uint32_t D = b.slab_depth();
  const size_t first = size_t(b.z_begin() / D) * per_layer;
  const size_t end = std::min(b.bricks().size(), size_t((b.z_end() + D - 1) / D) * per_layer);
  p.first_brick = first;
  p.bricks.assign(b.bricks().begin() + long(first), b.bricks().begin() + long(end));
  p.first_summary = b.first_layer();
  p.summaries.assign(b.summaries().begin() + b.first_layer(), b.summaries().begin() + b.layers_done());
  return p;
}

void pack_level(Pack& p, const LevelPart& part, const std::vector<Segment>& segs, uint64_t& bricks_written) {
  p.put(part.channel), p.put(part.level);
  p.put(part.record);
  p.put(part.range);
  p.put(part.first_brick), p.put(uint64_t(part.bricks.size()));
  uint8_t e[scv::kBrickEntryBytes];
  for (scv::BrickEntry entry : part.bricks) {
    if (entry.bytes) entry.offset = global_offset(segs, entry.offset), ++bricks_written;
    scv::encode_brick_entry(entry, e);
    p.put_bytes(e, sizeof e);
  }
  p.put(part.first_summary), p.put(uint64_t(part.summaries.size()));
  uint8_t s[scv::kSummaryEntryBytes];
  for (scv::SummaryEntry entry : part.summaries) {
    entry.offset = global_offset(segs, entry.offset);
    scv::encode_summary_entry(entry, s);
    p.put_bytes(s, sizeof s);
  }
}

Assembly::Assembly(uint32_t C, uint32_t L)
    : channels(C), seen(C, std::vector<uint8_t>(L, 0)), filled(C, std::vector<uint64_t>(L, 0)) {
  for (ChannelLevels& ch : channels) ch.levels.resize(L), ch.bricks.resize(L), ch.summaries.resize(L);
}

void Assembly::unpack(Pack& p) {
  while (p.at < p.bytes.size()) {
    const uint32_t c = p.get<uint32_t>(), l = p.get<uint32_t>();
    const scv::Level lv = p.get<scv::Level>();
    const Range range = p.get<Range>();
    if (c >= channels.size() || l >= channels[c].levels.size()) throw Error("internal error: a level number out of range");
    ChannelLevels& ch = channels[c];
    if (!seen[c][l]) {
      ch.levels[l] = lv;
      ch.levels[l].raw_bytes = ch.levels[l].compressed_bytes = 0;
      ch.bricks[l].resize(lv.brick_count());
      ch.summaries[l].resize(lv.blocks[2]);
      seen[c][l] = 1;
    }
    ch.levels[l].raw_bytes += lv.raw_bytes;
    ch.levels[l].compressed_bytes += lv.compressed_bytes;
    if (l == 0) ch.range.merge(range);
    const uint64_t first = p.get<uint64_t>(), count = p.get<uint64_t>();
    if (first + count > ch.bricks[l].size()) throw Error("internal error: brick entries out of range");
    for (uint64_t i = 0; i < count; ++i) ch.bricks[l][first + i] = scv::decode_brick_entry(p.get_bytes(scv::kBrickEntryBytes));
    const uint64_t sfirst = p.get<uint64_t>(), scount = p.get<uint64_t>();
    if (sfirst + scount > ch.summaries[l].size()) throw Error("internal error: summary entries out of range");
    for (uint64_t i = 0; i < scount; ++i)
      ch.summaries[l][sfirst + i] = scv::decode_summary_entry(p.get_bytes(scv::kSummaryEntryBytes));
    filled[c][l] += count + scount;
  }
}

void Assembly::check_complete() const {
  for (size_t c = 0; c < channels.size(); ++c)
    for (size_t l = 0; l < channels[c].levels.size(); ++l)
      if (!seen[c][l] || filled[c][l] != channels[c].bricks[l].size() + channels[c].summaries[l].size())
        throw Error("internal error: level " + std::to_string(l) + "'s entries are not all placed");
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
