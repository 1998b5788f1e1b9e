// NRRD (teem.sourceforge.net/nrrd/format.html): attached or detached data, raw or gzip encoding,
// 3D scalar volumes of 8/16-bit integers or 32-bit floats, either endianness. Read slab by slab
// (gzip: sequentially, through zlib's stream), so memory stays bounded.
//
// Every number in the header is hostile until checked: sizes, skips and offsets go through
// core/checked.hpp, the data must lie inside a regular file, and gzip data must be able to hold
// the volume (deflate expands at most 1032:1) before anything is allocated for it.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>

#include "core/checked.hpp"
#include "util/error.hpp"
#include "io/slab_source.hpp"

namespace sparsecast {
namespace {

// Deflate's largest expansion: one 258-byte match per ~2 bits at best, 1032:1 (zlib's FAQ). The
// gzip data after the header can hold at most this many times its size once decompressed.
constexpr uint64_t kMaxDeflateRatio = 1032;
// Header lines are short ("space directions" with 3 doubles is the longest in practice); a longer
// one is binary data read as header, and reading it whole would be an allocation of any size.
constexpr size_t kMaxHeaderLine = size_t(1) << 20;

std::string trim(const std::string& s) {
  const size_t a = s.find_first_not_of(" \t\r");
  const size_t b = s.find_last_not_of(" \t\r");
  return a == std::string::npos ? "" : s.substr(a, b - a + 1);
}

std::string lower(std::string s) {
  for (char& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Header text for a one-line message: control bytes as '?', at most 60 characters.
std::string printable(const std::string& s) {
  std::string out;
  for (size_t i = 0; i < s.size() && i < 60; ++i) out += (s[i] < 0x20 || s[i] == 0x7f) ? '?' : s[i];
  return s.size() > 60 ? out + "..." : out;
}

std::vector<std::string> split_ws(const std::string& s) {
  std::vector<std::string> out;
  for (size_t pos = 0;;) {
    const size_t a = s.find_first_not_of(" \t", pos);
    if (a == std::string::npos) return out;
    const size_t b = std::min(s.find_first_of(" \t", a), s.size());
    out.push_back(s.substr(a, b - a));
    pos = b;
  }
}

// The whole of `text` as a number: "12abc", "" or " 12" are not numbers (atol read them as 12 or 0).
template <typename T>
bool parse_number(const std::string& text, T& out) {
  const char* end = text.data() + text.size();
  const auto [p, ec] = std::from_chars(text.data(), end, out);
  return !text.empty() && ec == std::errc() && p == end;
}

// One header line into `line`, without its "\n" or "\r\n"; false at the end of the file before
// any byte. `offset` counts the bytes read, so the data of an attached header starts at it.
bool read_line(std::streambuf& in, std::string& line, uint64_t& offset, unsigned number, const std::string& where) {
  line.clear();
  for (;;) {
    const int c = in.sbumpc();
    if (c == std::char_traits<char>::eof()) return !line.empty();
    ++offset;
    if (c == '\n') break;
    if (line.size() == kMaxHeaderLine)
      throw Error(where + ": NRRD header line " + std::to_string(number) +
                  " is longer than 1 MiB (binary data where the header should be?)");
    line += char(c);
  }
  if (!line.empty() && line.back() == '\r') line.pop_back();
  return true;
}

// The data file's descriptor and gzip stream close on every path out: a constructor that throws
// (truncated data, no gzip magic) runs its members' destructors, not its own.
struct Fd {
  int fd = -1;
  Fd() = default;
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};
struct GzCloser {
  void operator()(gzFile_s* gz) const { gzclose(gz); }
};

class NrrdSource : public SlabSource {
 public:
  explicit NrrdSource(const std::string& path) : path_(path) {
    const std::string where = "'" + path + "'";
    std::ifstream in(path, std::ios::binary);
    if (!in) throw Error("cannot open NRRD '" + path + "'");
    std::streambuf& buf = *in.rdbuf();
    uint64_t offset = 0;  // bytes of header read
    std::string line;
    if (!read_line(buf, line, offset, 1, where) || line.rfind("NRRD000", 0) != 0)
      throw Error(where + " is not a NRRD file (no NRRD000x magic)");
    std::string type, encoding = "raw", endian, data_file, spacings, directions, sizes, dimension_text, origin;
    std::string byte_skip_text = "0", line_skip_text = "0";
    // The header ends at its first blank line; attached data starts right after it. A file that
    // ends before one has no attached data (only a detached header may end there).
    bool blank = false;
    for (unsigned number = 2; read_line(buf, line, offset, number, where); ++number) {
      if (line.empty()) {
        blank = true;
        break;
      }
      if (line[0] == '#') continue;
      const size_t colon = line.find(':');
      if (colon == 0 || colon == std::string::npos)
        throw Error(where + ": NRRD header line " + std::to_string(number) + " '" + printable(line) +
                    "' is neither a field ('name: value'), a key/value pair ('key:=value') nor a comment ('#')");
      if (line.compare(colon, 2, ":=") == 0) continue;  // key/value pair: metadata we do not use
      const std::string key = trim(line.substr(0, colon));
      const std::string value = trim(line.substr(colon + 1));
      if (key == "type") type = value;
      else if (key == "dimension") dimension_text = value;
      else if (key == "sizes") sizes = value;
      else if (key == "encoding") encoding = lower(value);
      else if (key == "endian") endian = lower(value);
      else if (key == "spacings") spacings = value;
      else if (key == "space directions") directions = value;
      else if (key == "space origin") origin = value;
      else if (key == "byte skip" || key == "byteskip") byte_skip_text = value;
      else if (key == "line skip" || key == "lineskip") line_skip_text = value;
      else if (key == "data file" || key == "datafile") {
        // LIST is followed by file names, one a line, that are not header lines: refuse here.
        if (value.rfind("LIST", 0) == 0 || value.find('%') != std::string::npos)
          throw Error(where + ": NRRD multi-file data ('" + printable(value) + "') is not supported");
        data_file = value;
      }
    }
    if (data_file.empty() && !blank)
      throw Error(where + ": the NRRD header has no 'data file' and does not end with a blank line, so it has no "
                          "attached data (truncated header?)");
    if (type == "uchar" || type == "unsigned char" || type == "uint8" || type == "uint8_t")
      info_.type = VoxelType::UInt8;
    else if (type == "ushort" || type == "unsigned short" || type == "unsigned short int" || type == "uint16" || type == "uint16_t")
      info_.type = VoxelType::UInt16;
    else if (type == "short" || type == "short int" || type == "signed short" || type == "signed short int" || type == "int16" || type == "int16_t")
      info_.type = VoxelType::Int16;
    else if (type == "float")
      info_.type = VoxelType::Float32;
    else
      throw Error(where + ": unsupported NRRD type '" + printable(type) + "' (uint8, uint16, int16 and float are)");
    int dimension = 0;
    if (!parse_number(dimension_text, dimension))
      throw Error(where + ": invalid NRRD dimension '" + printable(dimension_text) + "' (an integer)");
    std::vector<uint64_t> dims;
    for (const std::string& s : split_ws(sizes)) {
      uint64_t v = 0;
      if (!parse_number(s, v) || v == 0)
        throw Error(where + ": invalid NRRD sizes '" + printable(sizes) + "' (positive integers)");
      dims.push_back(v);
    }
    if (dims.size() != size_t(std::max(dimension, 0)))
      throw Error(where + ": NRRD sizes '" + printable(sizes) + "' has " + std::to_string(dims.size()) +
                  " values for dimension " + std::to_string(dimension));
    const bool component_axis = dimension == 4 && dims[0] == 1;  // a 4D volume of one component
    if (component_axis) dims.erase(dims.begin());
    if (dims.size() != 3)
      throw Error(where + ": only 3D scalar NRRD volumes are supported (dimension " + std::to_string(dimension) + ")");
    for (int a = 0; a < 3; ++a) {
      if (dims[a] > (uint64_t(1) << 30))
        throw Error(where + ": invalid NRRD sizes '" + printable(sizes) + "' (at most 2^30 each)");
      info_.dims[a] = uint32_t(dims[a]);
    }
    // The product, not each size, is what wraps: 2^30 cubed is 2^90 bytes, 0 in 64 bits.
    const uint64_t bytes =
        checked::volume_bytes(info_.dims, info_.type, where + ": NRRD sizes '" + printable(sizes) + "'");
    parse_spacing(where, spacings, directions, dimension, component_axis);
    if (!origin.empty()) parse_origin(where, origin);
    if (encoding == "gz") encoding = "gzip";
    if (encoding != "raw" && encoding != "gzip")
      throw Error(where + ": unsupported NRRD encoding '" + printable(encoding) + "' (raw and gzip are)");
    gzip_ = encoding == "gzip";
    if (!endian.empty() && endian != "little" && endian != "big")
      throw Error(where + ": invalid NRRD endian '" + printable(endian) + "' (little or big)");
    big_endian_ = endian == "big" && voxel_size(info_.type) > 1;
    int64_t byte_skip = 0, line_skip = 0;
    if (!parse_number(byte_skip_text, byte_skip) || byte_skip < -1)
      throw Error(where + ": invalid NRRD byte skip '" + printable(byte_skip_text) + "' (an integer >= -1)");
    if (!parse_number(line_skip_text, line_skip) || line_skip < 0)
      throw Error(where + ": invalid NRRD line skip '" + printable(line_skip_text) + "' (an integer >= 0)");

    uint64_t start = 0;  // where the data file's content after the header begins
    if (data_file.empty()) {
      data_path_ = path;
      start = offset;
    } else {
      const std::filesystem::path p(data_file);
      data_path_ = p.is_absolute() ? data_file : (std::filesystem::path(path).parent_path() / p).string();
    }
    in.close();
    const uint64_t file_size = open_data(where);
    // The spec's order: lines are skipped first, then bytes; both in attached data too.
    start = skip_lines(start, uint64_t(line_skip), file_size, where);
    if (gzip_) {
      // Byte skip applies to the decompressed stream for compressed encodings (teem's reader skips
      // "within the decompressed stream"); -1 would need the stream's end, unknown before reading it.
      if (byte_skip < 0)
        throw Error(where + ": NRRD 'byte skip: -1' is supported with raw encoding only, not gzip");
      uint8_t magic[2] = {0, 0};
      if (start > file_size || file_size - start < 2 || ::pread(fd_.fd, magic, 2, off_t(start)) != 2 ||
          magic[0] != 0x1f || magic[1] != 0x8b)
        throw Error(where + ": NRRD 'encoding: gzip' but the data in '" + data_path_ + "' at offset " +
                    std::to_string(start) + " does not start with the gzip magic 1f 8b");
      const uint64_t needed = checked::add(bytes, uint64_t(byte_skip), where + ": NRRD byte skip");
      if (checked::ceil_div(needed, kMaxDeflateRatio) > file_size - start)
        throw Error("'" + data_path_ + "' is truncated: gzip NRRD data needs " + std::to_string(needed) +
                    " bytes decompressed, more than the " + std::to_string(file_size - start) +
                    " compressed bytes after the header can hold (deflate expands at most 1032:1)");
      if (::lseek(fd_.fd, off_t(start), SEEK_SET) < 0) throw Error("cannot seek in '" + data_path_ + "'");
      gz_.reset(gzdopen(fd_.fd, "rb"));
      if (!gz_) throw Error("cannot open the gzip stream of '" + data_path_ + "'");
      fd_.fd = -1;  // owned by gz_ now
      skip_decompressed(uint64_t(byte_skip), where);
    } else {
      if (byte_skip == -1) {  // the data is the last bytes of the file
        if (file_size < bytes || file_size - bytes < start)
          throw Error("'" + data_path_ + "' is truncated: NRRD data ('byte skip: -1') needs " + std::to_string(bytes) +
                      " bytes after the header, the file has " +
                      std::to_string(file_size - std::min(start, file_size)));
        data_offset_ = file_size - bytes;
      } else {
        data_offset_ = checked::add(start, uint64_t(byte_skip), where + ": NRRD byte skip");
      }
      if (!checked::within(data_offset_, bytes, file_size))
        throw Error("'" + data_path_ + "' is truncated: NRRD data needs " + std::to_string(bytes) +
                    " bytes at offset " + std::to_string(data_offset_) + ", the file has " +
                    std::to_string(file_size > data_offset_ ? file_size - data_offset_ : 0) + " there");
    }
  }
  const VolumeInfo& info() const override { return info_; }
  std::string description() const override {
    return std::string("nrrd ") + (gzip_ ? "gzip " : "raw ") + path_;
  }
  bool reads_rows() const override { return !gzip_; }
  void read_rows(uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) override {
    if (gzip_) throw Error("internal error: gzip NRRD data must be read in order");
    pread_rows(fd_.fd, data_path_, data_offset_, info_, z, count, y, rows, dst);
    if (big_endian_) swap_bytes(dst, size_t(info_.dims[0]) * rows * count * voxel_size(info_.type));
  }
  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override {
    const size_t slice = size_t(info_.dims[0]) * info_.dims[1] * voxel_size(info_.type);
    const size_t bytes = slice * count;
    if (gzip_) {
      if (z != next_z_) throw Error("internal error: gzip NRRD data must be read in order");
      size_t done = 0;
      while (done < bytes) {
        const unsigned chunk = unsigned(std::min<size_t>(bytes - done, 1u << 30));
        const int n = gzread(gz_.get(), dst + done, chunk);
        if (n <= 0) throw Error("'" + path_ + "': gzip data is truncated or corrupt at slice " + std::to_string(z + done / slice));
        done += size_t(n);
      }
      next_z_ = z + count;
    } else {
      pread_rows(fd_.fd, data_path_, data_offset_, info_, z, count, 0, info_.dims[1], dst);
    }
    if (big_endian_) swap_bytes(dst, bytes);
  }

 private:
  // Opens the data file and returns its size. Only a regular file has a size to check the header
  // against: /dev/zero never ends, a directory has no bytes, and a FIFO would block the open.
  uint64_t open_data(const std::string& where) {
    const std::string what = data_path_ == path_ ? where : where + ": NRRD data file '" + data_path_ + "'";
    std::error_code ec;
    const auto status = std::filesystem::status(data_path_, ec);
    if (ec && ec != std::errc::no_such_file_or_directory) throw Error(what + " cannot be opened: " + ec.message());
    if (!std::filesystem::exists(status)) throw Error(what + " does not exist");
    if (!std::filesystem::is_regular_file(status))
      throw Error(what + " is not a regular file (a directory or a device has no size to check the data against)");
    fd_.fd = ::open(data_path_.c_str(), O_RDONLY);
    if (fd_.fd < 0) throw Error(what + " cannot be opened: " + std::strerror(errno));
    struct stat st {};
    if (::fstat(fd_.fd, &st) != 0 || !S_ISREG(st.st_mode)) throw Error(what + " is not a regular file");
    return uint64_t(st.st_size);
  }

  // Offset just past `lines` more "\n" from `offset` in the data file. The file's end stops the
  // skip with an Error: a line skip of 2^63 used to spin there forever.
  uint64_t skip_lines(uint64_t offset, uint64_t lines, uint64_t file_size, const std::string& where) const {
    std::vector<char> buf(lines ? 1 << 16 : 0);
    for (uint64_t skipped = 0; skipped < lines;) {
      ssize_t n = 0;
      if (offset < file_size)
        n = ::pread(fd_.fd, buf.data(), std::min<uint64_t>(buf.size(), file_size - offset), off_t(offset));
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0)
        throw Error(where + ": NRRD line skip " + std::to_string(lines) + " passes the end of '" + data_path_ +
                    "', which has " + std::to_string(skipped) + " line ends after the header");
      const char* p = buf.data();
      const char* const end = p + n;
      while (skipped < lines && p < end) {
        const void* nl = std::memchr(p, '\n', size_t(end - p));
        if (!nl) {
          p = end;
          break;
        }
        p = static_cast<const char*>(nl) + 1;
        ++skipped;
      }
      offset += uint64_t(p - buf.data());
    }
    return offset;
  }

  // Skips `count` decompressed bytes (byte skip with gzip). Bounded by the 1032:1 check above.
  void skip_decompressed(uint64_t count, const std::string& where) {
    std::vector<uint8_t> buf(count ? 1 << 16 : 0);
    for (uint64_t done = 0; done < count;) {
      const int n = gzread(gz_.get(), buf.data(), unsigned(std::min<uint64_t>(buf.size(), count - done)));
      if (n <= 0)
        throw Error(where + ": NRRD byte skip " + std::to_string(count) + " passes the end of the gzip data in '" +
                    data_path_ + "' (" + std::to_string(done) + " bytes decompressed)");
      done += uint64_t(n);
    }
  }

  void swap_bytes(uint8_t* data, size_t bytes) const {
    const size_t vs = voxel_size(info_.type);
    for (size_t i = 0; i < bytes; i += vs) std::reverse(data + i, data + i + vs);
  }

  // Spacing per axis from 'spacings', else from the lengths of the 'space directions' vectors. A
  // spacing that is not a finite number > 0 is an error: the renderer scales by it, and silently
  // using 1 instead rendered a squashed volume. The component axis of a 4D volume (dropped) is
  // not spatial, so the spec's "nan" / "none" for it is fine.
  void parse_spacing(const std::string& where, const std::string& spacings, const std::string& directions,
                     int dimension, bool component_axis) {
    const size_t skip = component_axis ? 1 : 0;
    if (!spacings.empty()) {
      const std::vector<std::string> values = split_ws(spacings);
      const std::string what = where + ": invalid NRRD spacings '" + printable(spacings) + "'";
      if (values.size() != size_t(dimension)) throw Error(what + " (needs " + std::to_string(dimension) + " values)");
      for (int a = 0; a < 3; ++a) {
        double d = 0;
        if (!parse_number(values[skip + a], d) || !std::isfinite(d) || d <= 0)
          throw Error(what + " (each spacing must be a finite number > 0)");
        info_.spacing[a] = d;
      }
    }
    if (!directions.empty()) {
      // "(x,y,z) (x,y,z) (x,y,z)", or "none" for a non-spatial axis; a spacing is a vector's length.
      const std::string what = where + ": invalid NRRD space directions '" + printable(directions) + "'";
      std::vector<double> lengths;
      for (size_t pos = directions.find_first_not_of(" \t"); pos != std::string::npos;
           pos = directions.find_first_not_of(" \t", pos)) {
        if (directions.compare(pos, 4, "none") == 0) {
          lengths.push_back(std::nan(""));
          pos += 4;
          continue;
        }
        const size_t close = directions.find(')', pos);
        if (directions[pos] != '(' || close == std::string::npos) throw Error(what + " (vectors like (1,0,0))");
        double sum = 0;
        const std::string inside = directions.substr(pos + 1, close - pos - 1);
        for (size_t a = 0; a <= inside.size();) {
          const size_t comma = std::min(inside.find(',', a), inside.size());
          double c = 0;
          if (!parse_number(trim(inside.substr(a, comma - a)), c)) throw Error(what + " (vectors like (1,0,0))");
          sum += c * c;
          a = comma + 1;
        }
        lengths.push_back(std::sqrt(sum));
        pos = close + 1;
      }
      if (lengths.size() != size_t(dimension)) throw Error(what + " (needs " + std::to_string(dimension) + " vectors)");
      for (int a = 0; a < 3; ++a) {
        const double len = lengths[skip + a];
        if (!std::isfinite(len) || len <= 0) throw Error(what + " (each axis needs a vector of finite length > 0)");
        if (spacings.empty()) info_.spacing[a] = len;
      }
    }
  }

  // 'space origin: (x,y,z)', the world position of the first sample: three finite numbers (the
  // spec gives one per space dimension; the volumes read here are 3D).
  void parse_origin(const std::string& where, const std::string& text) {
    const std::string what = where + ": invalid NRRD space origin '" + printable(text) + "' (three finite numbers, like (0,0,0))";
    if (text.size() < 2 || text.front() != '(' || text.back() != ')') throw Error(what);
    const std::string inside = text.substr(1, text.size() - 2);
    std::vector<double> values;
    for (size_t a = 0; a <= inside.size();) {
      const size_t comma = std::min(inside.find(',', a), inside.size());
      double c = 0;
      if (!parse_number(trim(inside.substr(a, comma - a)), c) || !std::isfinite(c)) throw Error(what);
      values.push_back(c);
      a = comma + 1;
    }
    if (values.size() != 3) throw Error(what);
    // The spec's origin is the position of the first sample (a voxel centre, as NRRD's samples
    // are cell-centred here); the .scv origin is the corner of voxel 0, half a voxel before.
    // Called after parse_spacing, so the spacing is the file's.
    info_.origin = Vec3{values[0], values[1], values[2]} - 0.5 * info_.spacing;
  }

  std::string path_, data_path_;
  VolumeInfo info_;
  uint64_t data_offset_ = 0;
  bool gzip_ = false, big_endian_ = false;
  Fd fd_;
  std::unique_ptr<gzFile_s, GzCloser> gz_;
  uint32_t next_z_ = 0;
};

}  // namespace

std::unique_ptr<SlabSource> open_nrrd_source(const std::string& path) { return std::make_unique<NrrdSource>(path); }

}  // namespace sparsecast
