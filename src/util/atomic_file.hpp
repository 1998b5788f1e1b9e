#pragma once
#include <cstdio>
#include <string>
#include <vector>

namespace sparsecast {

// What an output path gets: one rule for every command that writes (output_kind decides).
enum class OutputKind {
  kFile,    // a regular file or a new name: written to a temporary sibling, renamed onto it
  kStream,  // a character device, a FIFO or "-" (stdout): written in place, never replaced
};

// Decides what `path` gets; throws Error naming the path for a directory, a block device, a
// socket, a missing parent directory or a path that cannot be looked at (symlink loop, EACCES).
// A regular file reached through /dev or /proc (/dev/stdout redirected to a file) is a stream:
// its name is the system's, never to be replaced.
OutputKind output_kind(const std::string& path);

// What check_output looks for besides the kind.
struct OutputCheck {
  std::vector<std::string> inputs;  // files (or directories) this command reads: never the output
  bool force = true;                // false: an existing regular file or directory is refused
  bool directory = false;           // the output is a directory (an OME-Zarr store): no stream
};

// Checks one output before any work, so that a bad one costs nothing: its kind (a directory
// output refuses a device, a FIFO and "-" by name); without `force`, an existing file; an input
// that is the output (the same inode, hard link or symlink) or lies inside an output directory,
// refused whatever `force` says. "-" takes stdout over: the program's own messages go to stderr
// from then on (so that they do not mix with the output's bytes); one output at most may be "-".
void check_output(const std::string& path, const OutputCheck& check = {});
void check_outputs(const std::vector<std::string>& paths, const OutputCheck& check = {});  // empty paths skipped

// Writes a file through a temporary sibling ("PATH.tmp-PID") that is renamed onto PATH only by
// commit(), so that no half-written output is ever left under the final name. The destructor
// removes the temporary file if commit() was not reached (an exception, a full disk), and so does
// a SIGINT, SIGTERM or SIGHUP (install_signal_cleanup).
//
// A stream output (OutputKind::kStream: a character device such as /dev/null, a FIFO, "-") is
// opened in place instead and commit() only flushes and closes it; a FIFO with no reader is
// waited for (kFifoReaderWaitS), then refused, so that a run never hangs on one.
//
// One writer per output, by `replace`:
// - kIfThere (the default): commit() replaces PATH only if PATH already existed when this
//   AtomicFile was created (a render that overwrites its PNG);
// - kAlways: PATH is replaced whatever is there (--force);
// - kNever: PATH is never replaced. A command whose check_output refused an existing PATH (convert
//   without --force) says this: a file that appeared under PATH after that check, even before
//   this AtomicFile was made (another convert to the same output that finished first), stays.
// A file that appeared under PATH and is not to be replaced makes commit() fail with a message
// that says so.
enum class Replace { kIfThere, kAlways, kNever };
inline Replace replace_if(bool force) { return force ? Replace::kAlways : Replace::kNever; }

class AtomicFile {
 public:
  explicit AtomicFile(const std::string& path, Replace replace = Replace::kIfThere);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  FILE* handle() { return file_; }
  const std::string& temp_path() const { return temp_path_; }
  void write(const void* data, size_t bytes);  // throws Error (e.g. disk full), naming the path
  void commit();                               // flush, fsync-free close, rename; throws Error
  bool is_stream() const { return stream_; }

  static constexpr int kFifoReaderWaitS = 10;

 private:
  std::string path_;
  std::string temp_path_;
  FILE* file_ = nullptr;
  bool stream_ = false;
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

// Another process's temporary output (a distributed convert's or export's, made by rank 0) that
// this one's SIGINT, SIGTERM or SIGHUP removes too while the guard lives: under mpirun a rank
// killed outright (SIGKILL) leaves its files, and the ranks that mpirun then stops remove them.
// `directory`: a tree (AtomicDirectory's). Never removed by the destructor.
class SignalCleanup {
 public:
  explicit SignalCleanup(const std::string& path, bool directory = false);
  ~SignalCleanup();
  SignalCleanup(const SignalCleanup&) = delete;
  SignalCleanup& operator=(const SignalCleanup&) = delete;

 private:
  int slot_ = -1;
};

// Installs handlers for SIGINT, SIGTERM and SIGHUP that remove every live AtomicFile's temporary
// file (and AtomicDirectory's temporary tree) and then die by the signal (a shell's $? is 128 + signal); signals the process started
// with ignored (nohup) stay ignored. The front end calls it once at start.
void install_signal_cleanup();

}  // namespace sparsecast
