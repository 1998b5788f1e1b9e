// NRRD (teem.sourceforge.net/nrrd/format.html): attached or detached data, raw or gzip encoding,
// 3D scalar volumes of 8/16-bit integers or 32-bit floats, either endianness. Read slab by slab
// (gzip: sequentially, through zlib's stream), so memory stays bounded.
#include <fcntl.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/error.hpp"
#include "io/slab_source.hpp"

namespace sparsecast {
namespace {

std::string trim(const std::string& s) {
  const size_t a = s.find_first_not_of(" \t\r");
  const size_t b = s.find_last_not_of(" \t\r");
  return a == std::string::npos ? "" : s.substr(a, b - a + 1);
}

class NrrdSource : public SlabSource {
 public:
  explicit NrrdSource(const std::string& path) : path_(path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw Error("cannot open NRRD '" + path + "'");
    std::string line;
    std::getline(in, line);
    if (line.rfind("NRRD000", 0) != 0) throw Error("'" + path + "' is not a NRRD file (no NRRD000x magic)");
    std::string type, encoding = "raw", endian = "little", data_file, spacings, directions, sizes;
    int dimension = 0;
    long byte_skip = 0, line_skip = 0;
    while (std::getline(in, line)) {
      if (!line.empty() && line.back() == '\r') line.pop_back();
      if (line.empty()) break;  // end of header; attached data follows
      if (line[0] == '#') continue;
      const size_t colon = line.find(':');
      if (colon == std::string::npos || line.find(":=") == colon) continue;  // key/value pairs
      const std::string key = trim(line.substr(0, colon));
      const std::string value = trim(line.substr(colon + 1));
      if (key == "type") type = value;
      else if (key == "dimension") dimension = std::atoi(value.c_str());
      else if (key == "sizes") sizes = value;
      else if (key == "encoding") encoding = value;
      else if (key == "endian") endian = value;
      else if (key == "spacings") spacings = value;
      else if (key == "space directions") directions = value;
      else if (key == "byte skip") byte_skip = std::atol(value.c_str());
      else if (key == "line skip") line_skip = std::atol(value.c_str());
      else if (key == "data file" || key == "datafile") data_file = value;
    }
    if (type == "uchar" || type == "unsigned char" || type == "uint8" || type == "uint8_t")
      info_.type = VoxelType::UInt8;
    else if (type == "ushort" || type == "unsigned short" || type == "unsigned short int" || type == "uint16" || type == "uint16_t")
      info_.type = VoxelType::UInt16;
    else if (type == "short" || type == "short int" || type == "signed short" || type == "signed short int" || type == "int16" || type == "int16_t")
      info_.type = VoxelType::Int16;
    else if (type == "float")
      info_.type = VoxelType::Float32;
    else
      throw Error("'" + path + "': unsupported NRRD type '" + type + "' (uint8, uint16, int16 and float are)");
    std::istringstream size_stream(sizes);
    std::vector<long> dims;
    for (long v; size_stream >> v;) dims.push_back(v);
    if (dimension == 4 && dims.size() == 4 && dims[0] == 1) dims.erase(dims.begin());  // one component
    if (dims.size() != 3 || (dimension != 3 && dimension != 4))
      throw Error("'" + path + "': only 3D scalar NRRD volumes are supported (dimension " + std::to_string(dimension) + ")");
    for (int a = 0; a < 3; ++a) {
      if (dims[a] <= 0 || dims[a] > (1l << 30)) throw Error("'" + path + "': invalid NRRD sizes '" + sizes + "'");
      info_.dims[a] = uint32_t(dims[a]);
    }
    parse_spacing(spacings, directions);
    if (encoding == "gz") encoding = "gzip";
    if (encoding != "raw" && encoding != "gzip")
      throw Error("'" + path + "': unsupported NRRD encoding '" + encoding + "' (raw and gzip are)");
    gzip_ = encoding == "gzip";
    big_endian_ = endian == "big" && voxel_size(info_.type) > 1;
    if (byte_skip < 0) throw Error("'" + path + "': NRRD 'byte skip: -1' is not supported");
    if (data_file.empty()) {
      data_path_ = path;
      data_offset_ = uint64_t(in.tellg());
    } else {
      if (data_file.rfind("LIST", 0) == 0 || data_file.find('%') != std::string::npos)
        throw Error("'" + path + "': NRRD multi-file data ('" + data_file + "') is not supported");
      const std::filesystem::path p(data_file);
      data_path_ = p.is_absolute() ? data_file : (std::filesystem::path(path).parent_path() / p).string();
      std::ifstream data(data_path_, std::ios::binary);
      if (!data) throw Error("'" + path + "': NRRD data file '" + data_path_ + "' cannot be opened");
      for (long i = 0; i < line_skip; ++i) data.ignore(std::numeric_limits<std::streamsize>::max(), '\n');
      data_offset_ = uint64_t(data.tellg());
    }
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
      if (size < data_offset_ + info_.byte_size())
        throw Error("'" + data_path_ + "' is truncated: NRRD data needs " + std::to_string(info_.byte_size()) +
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

  void parse_spacing(const std::string& spacings, const std::string& directions) {
    if (!spacings.empty()) {
      std::istringstream s(spacings);
      for (int a = 0; a < 3; ++a) {
        std::string v;
        s >> v;
        const double d = std::atof(v.c_str());
        if (std::isfinite(d) && d > 0) info_.spacing[a] = d;
      }
    } else if (!directions.empty()) {
      // "(x,y,z) (x,y,z) (x,y,z)": spacing along each axis is the length of its vector.
      size_t pos = 0;
      for (int a = 0; a < 3; ++a) {
        const size_t open = directions.find('(', pos), close = directions.find(')', open);
        if (open == std::string::npos || close == std::string::npos) break;
        std::istringstream v(directions.substr(open + 1, close - open - 1));
        double c[3] = {0, 0, 0};
        char comma;
        v >> c[0] >> comma >> c[1] >> comma >> c[2];
        const double len = std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
        if (std::isfinite(len) && len > 0) info_.spacing[a] = len;
        pos = close + 1;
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
