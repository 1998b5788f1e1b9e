#include "util/atomic_file.hpp"

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>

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
  // Die by the signal (SA_RESETHAND restored the default action, SA_NODEFER lets it through), so
  // that a shell sees it as such ($? = 128 + N, and a loop stops on Ctrl-C); _exit is the fallback.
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

}  // namespace

void install_signal_cleanup() {
  struct sigaction action {};
  action.sa_handler = remove_temporaries_and_exit;
  action.sa_flags = SA_RESETHAND | SA_NODEFER;
  sigemptyset(&action.sa_mask);
  for (int s : {SIGINT, SIGTERM, SIGHUP}) {
    // A signal the process was started with ignored stays ignored (nohup, background jobs).
    struct sigaction old {};
    if (sigaction(s, nullptr, &old) == 0 && old.sa_handler == SIG_IGN) continue;
    sigaction(s, &action, nullptr);
  }
}

AtomicFile::AtomicFile(const std::string& path, bool replace_any)
    : path_(path), temp_path_(path + ".tmp-" + std::to_string(::getpid())) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw Error("output '" + path_ + "' is a directory");
  // symlink_status: a dangling symlink under the name exists too (and is replaced as before).
  may_replace_ = replace_any || std::filesystem::exists(std::filesystem::symlink_status(path, ec));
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
  if (!committed_) std::remove(temp_path_.c_str());
  unregister_cleanup(cleanup_slot_);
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
