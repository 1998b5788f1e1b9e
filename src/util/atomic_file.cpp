#include "util/atomic_file.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <thread>

#include "util/error.hpp"

namespace sparsecast {
namespace {

// Temporary files a signal must remove. A signal handler may only call async-signal-safe
// functions (unlink, _exit) and must not take locks or touch the heap, so the paths live in
// fixed slots: a slot is claimed (0 -> 1), filled, published (1 -> 2) and cleared (2 -> 0) with
// atomics; the handler unlinks the paths of published slots: state 2 a file, 3 a directory tree.
constexpr int kCleanupSlots = 64;
constexpr size_t kCleanupPathBytes = 4096;
std::atomic<int> g_slot_state[kCleanupSlots];
char g_slot_path[kCleanupSlots][kCleanupPathBytes];

int register_cleanup(const std::string& path, bool directory = false) {
  if (path.size() >= kCleanupPathBytes) return -1;  // not removed by a signal, still by the destructor
  for (int i = 0; i < kCleanupSlots; ++i) {
    int expected = 0;
    if (g_slot_state[i].compare_exchange_strong(expected, 1)) {
      std::memcpy(g_slot_path[i], path.c_str(), path.size() + 1);
      g_slot_state[i].store(directory ? 3 : 2);
      return i;
    }
  }
  return -1;
}

void unregister_cleanup(int slot) {
  if (slot >= 0) g_slot_state[slot].store(0);
}

// Removes `name` (relative to dirfd) and, for a directory, everything below it, with
// async-signal-safe calls only (openat, getdents64, unlinkat, close: no heap, no locks), so that a
// signal handler can use it. Entries are deleted while the directory is read, which may make
// getdents skip some: the directory is re-read from the start until it can be removed (bounded).
// Depth is bounded too (an OME-Zarr store is 6 deep).
void remove_tree_at(int dirfd, const char* name, int depth) {
  if (::unlinkat(dirfd, name, 0) == 0 || errno != EISDIR || depth > 16) return;
  const int fd = ::openat(dirfd, name, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
  if (fd < 0) return;
  alignas(8) char buffer[2048];
  for (int pass = 0; pass < 64; ++pass) {
    for (;;) {
      const long n = ::syscall(SYS_getdents64, fd, buffer, sizeof buffer);
      if (n <= 0) break;
      for (long at = 0; at < n;) {
        const auto* d = reinterpret_cast<const struct dirent64*>(buffer + at);
        at += d->d_reclen;
        const char* child = d->d_name;
        if (child[0] == '.' && (child[1] == 0 || (child[1] == '.' && child[2] == 0))) continue;
        remove_tree_at(fd, child, depth + 1);
      }
    }
    if (::unlinkat(dirfd, name, AT_REMOVEDIR) == 0 || errno != ENOTEMPTY) break;
    ::lseek(fd, 0, SEEK_SET);  // worker threads may still add files: read it again
  }
  ::close(fd);
}

extern "C" void remove_temporaries_and_exit(int signal_number) {
  for (int i = 0; i < kCleanupSlots; ++i) {
    const int state = g_slot_state[i].load();
    if (state == 2) ::unlink(g_slot_path[i]);
    if (state == 3) remove_tree_at(AT_FDCWD, g_slot_path[i], 0);
  }
  // Die by the signal, so that a shell sees it as such ($? = 128 + N, and a loop stops on Ctrl-C):
  // the default action back, the signal unblocked (sigaction and sigprocmask are async-signal-safe),
  // raised; _exit is the fallback. The default action came back only now, after the removals: with
  // SA_RESETHAND a second signal (timeout(1) sends its signal to the child and then to its process
  // group, so the child gets two) killed the process before the handler had removed anything.
  struct sigaction fallback {};
  fallback.sa_handler = SIG_DFL;
  sigemptyset(&fallback.sa_mask);
  ::sigaction(signal_number, &fallback, nullptr);
  sigset_t unblock;
  sigemptyset(&unblock);
  sigaddset(&unblock, signal_number);
  ::sigprocmask(SIG_UNBLOCK, &unblock, nullptr);
  ::raise(signal_number);
  ::_exit(128 + signal_number);
}

// rename(from, to) that fails with EEXIST instead of replacing `to`. renameat2's RENAME_NOREPLACE
// where the file system has it; elsewhere link + unlink, which also never replaces.
int rename_no_replace(const char* from, const char* to) {
  if (::renameat2(AT_FDCWD, from, AT_FDCWD, to, RENAME_NOREPLACE) == 0) return 0;
  if (errno != EINVAL && errno != ENOSYS) return -1;
  if (::link(from, to) != 0) return -1;
  ::unlink(from);
  return 0;
}

// stdout once "-" took it over: a descriptor of the original stdout (fd 1 then points at stderr).
int g_stdout_fd = -1;

int claim_stdout() {
  if (g_stdout_fd >= 0) return g_stdout_fd;
  std::fflush(stdout);
  g_stdout_fd = ::fcntl(STDOUT_FILENO, F_DUPFD_CLOEXEC, 3);
  if (g_stdout_fd < 0) throw Error(std::string("cannot write '-' (stdout): ") + std::strerror(errno));
  ::dup2(STDERR_FILENO, STDOUT_FILENO);  // printf's messages to stderr: stdout carries the output only
  return g_stdout_fd;
}

const char* file_type_name(mode_t mode) {
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISFIFO(mode)) return "a FIFO";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  if (S_ISDIR(mode)) return "a directory";
  return "not a regular file";
}

// Opens a stream output in place. A FIFO is opened without blocking, so that one with no reader
// (ENXIO) is retried for kFifoReaderWaitS and then refused instead of hanging the run; the
// descriptor is made blocking again for the writes. SIGPIPE is ignored from then on: a reader
// that goes away makes a write fail with EPIPE, reported as a failed write (exit 1), not a death
// by signal.
FILE* open_stream(const std::string& path) {
  ::signal(SIGPIPE, SIG_IGN);
  int fd = -1;
  if (path == "-") {
    fd = ::fcntl(claim_stdout(), F_DUPFD_CLOEXEC, 3);
  } else {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(AtomicFile::kFifoReaderWaitS);
    for (;;) {
      fd = ::open(path.c_str(), O_WRONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
      if (fd >= 0 || errno != ENXIO) break;
      if (std::chrono::steady_clock::now() > deadline)
        throw Error("cannot write '" + path + "': a FIFO with no reader (waited " +
                    std::to_string(AtomicFile::kFifoReaderWaitS) + " s)");
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    if (fd >= 0) ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
  }
  FILE* f = fd >= 0 ? ::fdopen(fd, "wb") : nullptr;
  if (!f) {
    const int saved = errno;
    if (fd >= 0) ::close(fd);
    throw Error("cannot write '" + path + "': " + std::strerror(saved));
  }
  return f;
}

}  // namespace

OutputKind output_kind(const std::string& path) {
  if (path == "-") return OutputKind::kStream;
  if (path.empty()) throw Error("an output path is empty");
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    const int saved = errno;
    struct stat link {};
    if (saved == ENOENT && ::lstat(path.c_str(), &link) == 0) return OutputKind::kFile;  // a dangling symlink: replaced
    if (saved != ENOENT) throw Error("cannot write '" + path + "': " + std::strerror(saved));
    std::error_code ec;
    const auto parent = std::filesystem::absolute(path, ec).parent_path();
    if (!std::filesystem::is_directory(parent, ec))
      throw Error("cannot write '" + path + "': directory '" + parent.string() + "' does not exist");
    return OutputKind::kFile;
  }
  if (S_ISCHR(st.st_mode) || S_ISFIFO(st.st_mode)) return OutputKind::kStream;
  if (S_ISDIR(st.st_mode)) throw Error("output '" + path + "' is a directory");
  if (!S_ISREG(st.st_mode))
    throw Error("output '" + path + "' is " + file_type_name(st.st_mode) +
                ": only a regular file, a character device, a FIFO or '-' is written");
  std::error_code ec;
  const std::string where = std::filesystem::absolute(path, ec).lexically_normal().string();
  if (where.rfind("/dev/", 0) == 0 || where.rfind("/proc/", 0) == 0) return OutputKind::kStream;
  return OutputKind::kFile;
}

void check_output(const std::string& path, const OutputCheck& check) {
  struct stat out {};
  const bool exists = path != "-" && ::stat(path.c_str(), &out) == 0;
  if (check.directory) {
    // An OME-Zarr store is a directory: an existing directory (or file) is replaced as a whole.
    if (path == "-") throw Error("output '-': an OME-Zarr store is a directory, not a stream");
    if (exists && !S_ISDIR(out.st_mode) && !S_ISREG(out.st_mode))
      throw Error("output '" + path + "' is " + file_type_name(out.st_mode) + ": an OME-Zarr store is a directory");
    if (!exists) output_kind(path);  // the parent directory, a symlink loop
  } else if (output_kind(path) == OutputKind::kStream) {
    if (path == "-") claim_stdout();
    return;  // nothing to replace, nothing that can be the input
  }
  if (!exists) return;
  if (!check.force) throw Error("output '" + path + "' exists (use --force to overwrite)");
  std::error_code ec;
  const std::filesystem::path out_path = std::filesystem::canonical(path, ec);
  for (const std::string& input : check.inputs) {
    struct stat in {};
    if (input.empty() || ::stat(input.c_str(), &in) != 0) continue;
    if (in.st_dev == out.st_dev && in.st_ino == out.st_ino)
      throw Error("output '" + path + "' is the input '" + input + "' itself: choose another output");
    // An output directory holding the input: replacing it would delete what is being read.
    const std::filesystem::path in_path = std::filesystem::canonical(input, ec);
    if (S_ISDIR(out.st_mode) && !ec && !out_path.empty()) {
      const auto rel = in_path.lexically_relative(out_path);
      if (!rel.empty() && *rel.begin() != "..")
        throw Error("output '" + path + "' holds the input '" + input + "': choose another output");
    }
  }
}

void check_outputs(const std::vector<std::string>& paths, const OutputCheck& check) {
  if (std::count(paths.begin(), paths.end(), std::string("-")) > 1)
    throw Error("only one output can be '-' (stdout)");
  for (const std::string& path : paths)
    if (!path.empty()) check_output(path, check);
}

void install_signal_cleanup() {
  struct sigaction action {};
  action.sa_handler = remove_temporaries_and_exit;
  action.sa_flags = 0;
  // While the handler removes the temporaries, the three signals wait (in this thread; another
  // thread that takes one runs the same removals, harmlessly twice, before it dies by it).
  sigemptyset(&action.sa_mask);
  for (int s : {SIGINT, SIGTERM, SIGHUP}) sigaddset(&action.sa_mask, s);
  for (int s : {SIGINT, SIGTERM, SIGHUP}) {
    // A signal the process was started with ignored stays ignored (nohup, background jobs).
    struct sigaction old {};
    if (sigaction(s, nullptr, &old) == 0 && old.sa_handler == SIG_IGN) continue;
    sigaction(s, &action, nullptr);
  }
}

SignalCleanup::SignalCleanup(const std::string& path, bool directory) : slot_(register_cleanup(path, directory)) {}
SignalCleanup::~SignalCleanup() { unregister_cleanup(slot_); }

AtomicFile::AtomicFile(const std::string& path, Replace replace) : path_(path) {
  if (output_kind(path) == OutputKind::kStream) {
    stream_ = true;
    file_ = open_stream(path);
    return;
  }
  temp_path_ = path + ".tmp-" + std::to_string(::getpid());
  std::error_code ec;
  // symlink_status: a dangling symlink under the name exists too (and is replaced as before).
  may_replace_ = replace == Replace::kAlways ||
                 (replace == Replace::kIfThere && std::filesystem::exists(std::filesystem::symlink_status(path, ec)));
  cleanup_slot_ = register_cleanup(temp_path_);
  file_ = std::fopen(temp_path_.c_str(), "wb");
  if (!file_) {
    const int saved = errno;
    unregister_cleanup(cleanup_slot_);
    throw Error("cannot write '" + path_ + "': " + std::strerror(saved));
  }
}

AtomicFile::~AtomicFile() {
  if (file_) std::fclose(file_);
  if (!committed_ && !stream_) std::remove(temp_path_.c_str());
  unregister_cleanup(cleanup_slot_);
}

void AtomicFile::write(const void* data, size_t bytes) {
  if (bytes && std::fwrite(data, 1, bytes, file_) != bytes)
    throw Error("writing '" + path_ + "' failed: " + std::strerror(errno) +
                (stream_ ? "" : " (partial output removed)"));
}

void AtomicFile::commit() {
  // The final flush and close are checked too: a full device or disk often fails only there.
  const bool flushed = std::fflush(file_) == 0;
  const int saved_errno = errno;
  const bool closed = std::fclose(file_) == 0;
  file_ = nullptr;
  if (!flushed || !closed)
    throw Error("writing '" + path_ + "' failed: " + std::strerror(flushed ? errno : saved_errno) +
                (stream_ ? "" : " (partial output removed)"));
  if (stream_) {
    committed_ = true;  // written in place: nothing to rename
    return;
  }
  const int renamed = may_replace_ ? std::rename(temp_path_.c_str(), path_.c_str())
                                   : rename_no_replace(temp_path_.c_str(), path_.c_str());
  if (renamed != 0) {
    if (errno == EEXIST)
      throw Error("output '" + path_ + "' was created by another writer while this run wrote it; it was not "
                  "replaced");
    throw Error("cannot rename '" + temp_path_ + "' to '" + path_ + "': " + std::strerror(errno));
  }
  committed_ = true;
}

AtomicDirectory::AtomicDirectory(const std::string& path, bool replace_any) : path_(path) {
  std::error_code ec;
  may_replace_ = replace_any;
  std::string pattern = path;
  while (pattern.size() > 1 && pattern.back() == '/') pattern.pop_back();  // "out.zarr/" names out.zarr
  path_ = pattern;
  pattern += ".tmp-" + std::to_string(::getpid()) + "-XXXXXX";
  if (!::mkdtemp(pattern.data()))
    throw Error("cannot write '" + path_ + "': " + std::strerror(errno));
  temp_path_ = pattern;
  // mkdtemp makes the directory 0700; an output store gets the usual 0777 & ~umask.
  const mode_t mask = ::umask(0);
  ::umask(mask);
  ::chmod(temp_path_.c_str(), 0777 & ~mask);
  cleanup_slot_ = register_cleanup(temp_path_, true);
}

AtomicDirectory::~AtomicDirectory() {
  if (!committed_) {
    std::error_code ec;
    std::filesystem::remove_all(temp_path_, ec);
  }
  unregister_cleanup(cleanup_slot_);
}

void AtomicDirectory::commit() {
  std::error_code ec;
  const bool exists = std::filesystem::exists(std::filesystem::symlink_status(path_, ec));
  if (exists && may_replace_) {
    // Swap, then remove the old output (now under the temporary name): PATH is never missing.
    if (::renameat2(AT_FDCWD, temp_path_.c_str(), AT_FDCWD, path_.c_str(), RENAME_EXCHANGE) == 0) {
      committed_ = true;
      std::filesystem::remove_all(temp_path_, ec);
      return;
    }
    if (errno != EINVAL && errno != ENOSYS)
      throw Error("cannot replace '" + path_ + "': " + std::strerror(errno));
    // No RENAME_EXCHANGE on this file system: move the old one aside first.
    const std::string old = temp_path_ + "-old";
    if (std::rename(path_.c_str(), old.c_str()) != 0)
      throw Error("cannot replace '" + path_ + "': " + std::strerror(errno));
    if (std::rename(temp_path_.c_str(), path_.c_str()) != 0) {
      const int saved = errno;
      std::rename(old.c_str(), path_.c_str());
      throw Error("cannot rename '" + temp_path_ + "' to '" + path_ + "': " + std::strerror(saved));
    }
    committed_ = true;
    std::filesystem::remove_all(old, ec);
    return;
  }
  // rename_no_replace's link fallback does not work for directories; RENAME_NOREPLACE is in every
  // Linux file system sparsecast writes to (ext4, xfs, btrfs, tmpfs).
  if (::renameat2(AT_FDCWD, temp_path_.c_str(), AT_FDCWD, path_.c_str(), RENAME_NOREPLACE) != 0) {
    if (errno == EEXIST || errno == ENOTEMPTY)
      throw Error("output '" + path_ + "' was created by another writer while this run wrote it; it was not "
                  "replaced");
    throw Error("cannot rename '" + temp_path_ + "' to '" + path_ + "': " + std::strerror(errno));
  }
  committed_ = true;
}

}  // namespace sparsecast
