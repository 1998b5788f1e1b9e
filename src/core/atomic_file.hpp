#pragma once
#include <cstdio>
#include <string>

namespace sparsecast {

// Writes a file through a temporary sibling ("PATH.tmp-PID") that is renamed over PATH only by
// commit(), so that no half-written output is ever left under the final name. The destructor
// removes the temporary file if commit() was not reached (an exception, a full disk).
class AtomicFile {
 public:
  explicit AtomicFile(const std::string& path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  FILE* handle() { return file_; }
  const std::string& temp_path() const { return temp_path_; }
  void write(const void* data, size_t bytes);  // throws Error (e.g. disk full), naming the path
  void commit();                               // flush, fsync-free close, rename; throws Error

 private:
  std::string path_;
  std::string temp_path_;
  FILE* file_ = nullptr;
  bool committed_ = false;
};

}  // namespace sparsecast
