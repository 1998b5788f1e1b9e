#pragma once
// The interface between io/chunk_store (in every sparsecast program) and the libcurl module,
// libsparsecast_curl.so (io/curl/curl_transport.cpp), loaded by util/module_loader on the first
// http:// or https:// store: linked into the program, libcurl and what it pulls in (TLS, Kerberos,
// LDAP, SSH, IDN: about 25 shared objects) were loaded by every command at start. Unlike the FFmpeg
// module's C interface, this one passes the transport's C++ types (HttpTransport, HttpOptions,
// std::string): the module is built by the same build as the program, and the record sizes below
// are checked when it loads, so that a module from another build is refused, not misread.
#include <cstddef>
#include <string>

#include "io/chunk_store.hpp"

namespace sparsecast::zarr {

constexpr int kCurlModuleAbi = 1;

struct CurlModuleApi {
  int abi = kCurlModuleAbi;
  size_t options_bytes = sizeof(HttpOptions), response_bytes = sizeof(HttpResponse),
         transfer_bytes = sizeof(HttpTransfer);
  // A libcurl transport (owned by the caller, deleted through its virtual destructor), or nullptr
  // with the reason in *error.
  HttpTransport* (*make)(const HttpOptions& options, std::string* error) = nullptr;
};

}  // namespace sparsecast::zarr

// The module's one exported symbol.
extern "C" {
typedef const sparsecast::zarr::CurlModuleApi* (*SparsecastCurlApiFn)();
}
#define SPARSECAST_CURL_API_SYMBOL "sparsecast_curl_api"
