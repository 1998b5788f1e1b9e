#pragma once
#include <cstdio>
#include <string>

namespace sparsecast {

// Writes a file through a temporary sibling ("PATH.tmp-PID") that is renamed onto PATH only by
// commit(), so that no half-written output is ever left under the final name. The destructor
// removes the temporary file if commit() was not reached (an exception, a full disk), and so does
// a SIGINT, SIGTERM or SIGHUP (install_signal_cleanup).
//
// One writer per output: without `replace_any`, commit() replaces PATH only if PATH already
// existed when this AtomicFile was created (a render that overwrites its PNG); a file that
// appeared under PATH while this run was writing (another convert to the same output) is never
// replaced: commit() fails with a message that says so, and the other writer's file stays.
class AtomicFile {
 public:
  explicit AtomicFile(const std::string& path, bool replace_any = false);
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
  bool may_replace_ = false;
  int cleanup_slot_ = -1;
};

// The same for an output directory (an OME-Zarr store): the caller fills temp_path() (a fresh
// sibling "PATH.tmp-PID-XXXXXX", created here), commit() renames it onto PATH. Without
// `replace_any` an existing PATH is never replaced (as AtomicFile); with it, an existing PATH (a
// directory or a file) is swapped out atomically (renameat2 RENAME_EXCHANGE) and then removed, so
// PATH always names either the old or the complete new output. The destructor, and a SIGINT,
// SIGTERM or SIGHUP, remove the temporary tree.
class AtomicDirectory {
 public:
  explicit AtomicDirectory(const std::string& path, bool replace_any = false);
  ~AtomicDirectory();
  AtomicDirectory(const AtomicDirectory&) = delete;
  AtomicDirectory& operator=(const AtomicDirectory&) = delete;

  const std::string& temp_path() const { return temp_path_; }
  void commit();  // throws Error

 private:
  std::string path_;
  std::string temp_path_;
  bool committed_ = false;
  bool may_replace_ = false;
  int cleanup_slot_ = -1;
};

// Installs handlers for SIGINT, SIGTERM and SIGHUP that remove every live AtomicFile's temporary
// file (and AtomicDirectory's temporary tree) and then die by the signal (a shell's $? is 128 + signal); signals the process started
// with ignored (nohup) stay ignored. The front end calls it once at start.
void install_signal_cleanup();

}  // namespace sparsecast
