#pragma once
// Optional parts of sparsecast that live in shared objects of their own, loaded with dlopen on
// first use rather than linked in: FFmpeg's encoders (io/ffmpeg) and libcurl (io/curl). Linked
// into the program, their libraries and what those pull in were loaded by every command at start
// (FFmpeg about 110 shared objects, libcurl about 25: TLS, Kerberos, LDAP, SSH; docs/benchmarks.md,
// issue 31 item 5), although most commands never write a movie or read a URL.
#include <string>

namespace sparsecast {

// The address of `symbol` in the module `file` (e.g. "libsparsecast_curl.so"), loaded once per
// process (RTLD_NOW | RTLD_LOCAL) and never unloaded. Looked for beside the object holding this
// code (the program, or the Python module's .so: dladdr), beside /proc/self/exe (a program found on
// PATH, for which dladdr gives a bare name), in ../lib/sparsecast from either (an installed
// bin/sparsecast), then in the build and the install directories. Throws Error, one line starting
// with `what`: the module not found (the paths looked in, then `hint`), not loadable (dlerror), or
// without the symbol (another build's module).
void* module_symbol(const std::string& file, const char* symbol, const std::string& what, const std::string& hint = "");

}  // namespace sparsecast
