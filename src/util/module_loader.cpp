#include "util/module_loader.hpp"

#include <dlfcn.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <mutex>
#include <vector>

#include "util/error.hpp"

#ifndef SPARSECAST_MODULE_BUILD_DIR
#define SPARSECAST_MODULE_BUILD_DIR "."
#endif
#ifndef SPARSECAST_MODULE_INSTALL_DIR
#define SPARSECAST_MODULE_INSTALL_DIR "/usr/local/lib/sparsecast"
#endif

namespace sparsecast {
namespace {

std::vector<std::string> candidates(const std::string& file) {
  std::vector<std::string> paths;
  auto add = [&](const std::filesystem::path& p) {
    // Absolute: dlopen searches the library path for a name without a '/'.
    std::error_code ec;
    const std::string s = std::filesystem::absolute(p, ec).lexically_normal().string();
    if (ec) return;
    if (std::find(paths.begin(), paths.end(), s) == paths.end()) paths.push_back(s);
  };
  auto near = [&](const std::filesystem::path& object) {
    const std::filesystem::path dir = object.parent_path();
    add(dir / file);
    add(dir / ".." / "lib" / "sparsecast" / file);
  };
  Dl_info info{};
  if (dladdr(reinterpret_cast<void*>(&module_symbol), &info) && info.dli_fname &&
      std::string(info.dli_fname).find('/') != std::string::npos)
    near(info.dli_fname);
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) near(exe);
  add(std::filesystem::path(SPARSECAST_MODULE_BUILD_DIR) / file);
  add(std::filesystem::path(SPARSECAST_MODULE_INSTALL_DIR) / file);
  return paths;
}

}  // namespace

void* module_symbol(const std::string& file, const char* symbol, const std::string& what, const std::string& hint) {
  // One handle per module file for the process (dlopen counts references; a module that keeps
  // global state, as FFmpeg and libcurl do, must not be unloaded under its threads).
  static std::mutex mutex;
  static std::map<std::string, void*> handles;
  const std::lock_guard<std::mutex> lock(mutex);
  void*& handle = handles[file];
  std::string path;
  if (!handle) {
    std::string tried;
    for (const std::string& p : candidates(file)) {
      std::error_code ec;
      if (std::filesystem::exists(p, ec)) {
        path = p;
        break;
      }
      tried += (tried.empty() ? "" : ", ") + p;
    }
    if (path.empty()) throw Error(what + " needs the module " + file + ", not found (looked in " + tried + ")" + hint);
    handle = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
    if (!handle) throw Error(what + ": cannot load " + path + ": " + dlerror());
  }
  void* address = dlsym(handle, symbol);
  if (!address) throw Error(what + ": " + (path.empty() ? file : path) + " is not this sparsecast's module (rebuild it)");
  return address;
}

}  // namespace sparsecast
