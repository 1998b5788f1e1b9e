#include "core/atomic_file.hpp"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>

#include "core/error.hpp"

namespace sparsecast {
namespace {

// Temporary files a signal must remove. A signal handler may only call async-signal-safe
// functions (unlink, _exit) and must not take locks or touch the heap, so the paths live in
// fixed slots: a slot is claimed (0 -> 1), filled, published (1 -> 2) and cleared (2 -> 0) with
// atomics; the handler unlinks the paths of published slots.
constexpr int kCleanupSlots = 64;
constexpr size_t kCleanupPathBytes = 4096;
std::atomic<int> g_slot_state[kCleanupSlots];
char g_slot_path[kCleanupSlots][kCleanupPathBytes];

int register_cleanup(const std::string& path) {
  if (path.size() >= kCleanupPathBytes) return -1;  // not removed by a signal, still by the destructor
  for (int i = 0; i < kCleanupSlots; ++i) {
    int expected = 0;
    if (g_slot_state[i].compare_exchange_strong(expected, 1)) {
      std::memcpy(g_slot_path[i], path.c_str(), path.size() + 1);
      g_slot_state[i].store(2);
      return i;
    }
  }
  return -1;
}

void unregister_cleanup(int slot) {
  if (slot >= 0) g_slot_state[slot].store(0);
}

extern "C" void remove_temporaries_and_exit(int signal_number) {
  for (int i = 0; i < kCleanupSlots; ++i)
    if (g_slot_state[i].load() == 2) ::unlink(g_slot_path[i]);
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

}  // namespace sparsecast
