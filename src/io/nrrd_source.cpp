// NRRD (teem.sourceforge.net/nrrd/format.html): attached or detached data, raw or gzip encoding,
// 3D scalar volumes of 8/16-bit integers or 32-bit floats, either endianness. Read slab by slab
// (gzip: sequentially, through zlib's stream), so memory stays bounded.
//
// Every number in the header is hostile until checked: it is read whole (not atol's prefix), and
// sizes go through core/checked.hpp.
#include <fcntl.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

#include "core/checked.hpp"
#include "core/error.hpp"
#include "io/slab_source.hpp"

namespace sparsecast {
namespace {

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
    std::string type, encoding = "raw", endian, data_file, spacings, directions, sizes, dimension_text;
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

    if (data_file.empty()) {
      data_path_ = path;
      data_offset_ = offset;
    } else {
      const std::filesystem::path p(data_file);
      data_path_ = p.is_absolute() ? data_file : (std::filesystem::path(path).parent_path() / p).string();
      std::ifstream data(data_path_, std::ios::binary);
      if (!data) throw Error(where + ": NRRD data file '" + data_path_ + "' cannot be opened");
      for (int64_t i = 0; i < line_skip; ++i) data.ignore(std::numeric_limits<std::streamsize>::max(), '\n');
      data_offset_ = uint64_t(data.tellg());
    }
    if (byte_skip < 0) throw Error(where + ": NRRD 'byte skip: -1' is not supported");
    data_offset_ += gzip_ ? 0 : uint64_t(byte_skip);
    fd_ = ::open(data_path_.c_str(), O_RDONLY);
    if (fd_ < 0) throw Error("cannot open NRRD data '" + data_path_ + "'");
    if (gzip_) {
      if (::lseek(fd_, off_t(data_offset_), SEEK_SET) < 0) throw Error("cannot seek in '" + data_path_ + "'");
      gz_ = gzdopen(fd_, "rb");
      if (!gz_) throw Error("cannot open the gzip stream of '" + data_path_ + "'");
      fd_ = -1;  // owned by gz_ now
    } else {
      const uint64_t size = std::filesystem::file_size(data_path_);
      if (size < data_offset_ + bytes)
        throw Error("'" + data_path_ + "' is truncated: NRRD data needs " + std::to_string(bytes) +
                    " bytes after the header, the file has " + std::to_string(size > data_offset_ ? size - data_offset_ : 0));
    }
  }
  ~NrrdSource() override {
    if (gz_) gzclose(gz_);
    if (fd_ >= 0) ::close(fd_);
  }
  const VolumeInfo& info() const override { return info_; }
  std::string description() const override {
    return std::string("nrrd ") + (gzip_ ? "gzip " : "raw ") + path_;
  }
  bool reads_rows() const override { return !gzip_; }
  void read_rows(uint32_t z, uint32_t count, uint32_t y, uint32_t rows, uint8_t* dst) override {
    if (gzip_) throw Error("internal error: gzip NRRD data must be read in order");
    pread_rows(fd_, data_path_, data_offset_, info_, z, count, y, rows, dst);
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
        const int n = gzread(gz_, dst + done, chunk);
        if (n <= 0) throw Error("'" + path_ + "': gzip data is truncated or corrupt at slice " + std::to_string(z + done / slice));
        done += size_t(n);
      }
      next_z_ = z + count;
    } else {
      pread_rows(fd_, data_path_, data_offset_, info_, z, count, 0, info_.dims[1], dst);
    }
    if (big_endian_) swap_bytes(dst, bytes);
  }

 private:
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

  std::string path_, data_path_;
  VolumeInfo info_;
  uint64_t data_offset_ = 0;
  bool gzip_ = false, big_endian_ = false;
  int fd_ = -1;
  gzFile gz_ = nullptr;
  uint32_t next_z_ = 0;
};

}  // namespace

std::unique_ptr<SlabSource> open_nrrd_source(const std::string& path) { return std::make_unique<NrrdSource>(path); }

}  // namespace sparsecast
