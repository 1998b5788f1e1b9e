#include "core/atomic_file.hpp"

#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "core/error.hpp"

namespace sparsecast {

AtomicFile::AtomicFile(const std::string& path)
    : path_(path), temp_path_(path + ".tmp-" + std::to_string(::getpid())) {
  file_ = std::fopen(temp_path_.c_str(), "wb");
  if (!file_)
    throw Error("cannot write '" + path_ + "': " + std::strerror(errno));
}

AtomicFile::~AtomicFile() {
  if (file_) std::fclose(file_);
  if (!committed_) std::remove(temp_path_.c_str());
}

void AtomicFile::write(const void* data, size_t bytes) {
  if (bytes && std::fwrite(data, 1, bytes, file_) != bytes)
    throw Error("writing '" + path_ + "' failed: " + std::strerror(errno) +
                " (partial output removed)");
}

void AtomicFile::commit() {
  const bool flushed = std::fflush(file_) == 0;
  const int saved_errno = errno;
  const bool closed = std::fclose(file_) == 0;
  file_ = nullptr;
  if (!flushed || !closed)
    throw Error("writing '" + path_ + "' failed: " + std::strerror(flushed ? errno : saved_errno) +
                " (partial output removed)");
  if (std::rename(temp_path_.c_str(), path_.c_str()) != 0)
    throw Error("cannot rename '" + temp_path_ + "' to '" + path_ + "': " + std::strerror(errno));
  committed_ = true;
}

}  // namespace sparsecast
