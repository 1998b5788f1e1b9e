// The local-directory chunk store: keys are paths, a read is done where wait() is called (so the
// reader's threads read the files in parallel, as they did before the store existed), by pread.
#include "io/chunk_store.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <strings.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <mutex>

#include "util/error.hpp"
#include "util/json_input.hpp"
#include "io/raw_volume.hpp"

namespace sparsecast::zarr {
namespace {

namespace fs = std::filesystem;

std::mutex options_mutex;
HttpOptions current_options;

struct Fd {
  int fd = -1;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

void pread_all(int fd, uint8_t* dst, uint64_t size, uint64_t offset, const std::string& what) {
  for (uint64_t done = 0; done < size;) {
    const ssize_t n = ::pread(fd, dst + done, size - done, off_t(offset + done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw Error(what + " is truncated or unreadable");
    done += uint64_t(n);
  }
}

class LocalRequest : public Request {
 public:
  explicit LocalRequest(ReadRequest r) : r_(std::move(r)) {}
  void cancel() override { cancelled_ = true; }
  ReadResult wait() override {
    if (cancelled_) throw Error(r_.what + ": the read was cancelled");
    ReadResult out;
    Fd f;
    // O_NONBLOCK: a FIFO named like a chunk must not block the open; it is refused below.
    f.fd = ::open(r_.key.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
    if (f.fd < 0) {
      if (errno == ENOENT || errno == ENOTDIR) {
        out.missing = true;
        return out;
      }
      throw Error(r_.what + " cannot be opened: " + std::strerror(errno));
    }
    struct stat st {};
    if (::fstat(f.fd, &st) != 0 || !S_ISREG(st.st_mode)) throw Error(r_.what + " is not a regular file");
    const uint64_t size = uint64_t(st.st_size);
    out.object_size = size;
    uint64_t offset = r_.offset, length = r_.length;
    if (r_.suffix) {
      length = std::min(length, size);
      offset = size - length;
    } else if (length == UINT64_MAX) {
      if (size > r_.max_bytes)
        throw Error(r_.what + " is " + std::to_string(size) + " bytes, more than " +
                    (r_.limit_text.empty() ? std::to_string(r_.max_bytes) : r_.limit_text));
      length = size;
    } else {
      if (length > r_.max_bytes) throw Error(r_.what + ": a range of " + std::to_string(length) + " bytes is too long");
      // A range past the end reads what is there (the caller sees the short result).
      length = offset >= size ? 0 : std::min(length, size - offset);
    }
    out.bytes.resize(length);
    pread_all(f.fd, out.bytes.data(), length, offset, r_.what);
    return out;
  }

 private:
  ReadRequest r_;
  bool cancelled_ = false;
};

bool has_file(const std::string& p) {
  std::error_code ec;
  // The name, not its target: a .zarray that is a symlink loop marks a Zarr directory, whose
  // read then names it and the loop (fs::exists would say "no such file").
  return fs::exists(fs::symlink_status(p, ec));
}

fs::path absolute_dir(const std::string& base) {
  fs::path abs = fs::absolute(base).lexically_normal();
  if (abs.filename().empty()) abs = abs.parent_path();  // "group/0/"
  return abs;
}

class LocalStore : public ChunkStore {
 public:
  std::string join(const std::string& base, const std::string& name) const override {
    return (fs::path(base) / name).string();
  }
  std::string parent(const std::string& base) const override { return absolute_dir(base).parent_path().string(); }
  std::string name(const std::string& base) const override { return absolute_dir(base).filename().string(); }
  std::unique_ptr<Request> submit(ReadRequest request) override {
    return std::make_unique<LocalRequest>(std::move(request));
  }
  bool exists(const std::string& key) override { return has_file(key); }
  std::optional<nlohmann::json> read_json(const std::string& key) override {
    if (!has_file(key)) return std::nullopt;
    // A store's metadata is a regular file: a FIFO named .zarray would block the open (JSON from
    // pipes is for scenes and transfer functions only).
    require_regular_file(key);
    return parse_json(read_json_file(key, "Zarr metadata"), "'" + key + "'");
  }
};

}  // namespace

void set_http_options(const HttpOptions& options) {
  std::lock_guard lock(options_mutex);
  current_options = options;
}

HttpOptions http_options() {
  std::lock_guard lock(options_mutex);
  return current_options;
}

bool is_url(const std::string& location) {
  const auto starts = [&](const char* scheme) {
    const size_t n = std::strlen(scheme);
    return location.size() > n && strncasecmp(location.c_str(), scheme, n) == 0;
  };
  return starts("http://") || starts("https://");
}

std::shared_ptr<ChunkStore> local_store() {
  static const std::shared_ptr<ChunkStore> store = std::make_shared<LocalStore>();
  return store;
}

std::shared_ptr<ChunkStore> open_store(const std::string& location) {
  if (!is_url(location)) return local_store();
  // One HTTP store (its connections, its bounded pool of requests and its cache) for every URL a
  // process opens while the options stay the same: the index check and the reader that follow it
  // open the same dataset, one after the other, and its metadata is then read once. Kept to the
  // end of the process (never destroyed: its transport's thread is not joined during exit).
  static std::mutex mutex;
  static auto* shared = new std::shared_ptr<ChunkStore>;
  static HttpOptions shared_options;
  const HttpOptions options = http_options();
  std::lock_guard lock(mutex);
  if (!*shared || !(shared_options == options)) {
    *shared = http_store(curl_transport(options), options);
    shared_options = options;
  }
  return *shared;
}

}  // namespace sparsecast::zarr
