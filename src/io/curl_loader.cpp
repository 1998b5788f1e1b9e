// curl_transport (io/chunk_store.hpp): the libcurl transport, made by the module that holds libcurl
// (io/curl_module.hpp), loaded on the first http:// or https:// store.
#include <memory>
#include <string>

#include "io/chunk_store.hpp"
#include "io/curl_module.hpp"
#include "util/error.hpp"
#include "util/module_loader.hpp"

namespace sparsecast::zarr {

std::shared_ptr<HttpTransport> curl_transport(const HttpOptions& options) {
  static const CurlModuleApi* api = [] {
    const std::string what = "reading an http:// or https:// store";
    auto fn = reinterpret_cast<SparsecastCurlApiFn>(module_symbol("libsparsecast_curl.so", SPARSECAST_CURL_API_SYMBOL, what));
    const CurlModuleApi* a = fn();
    const CurlModuleApi here;  // this build's record sizes
    if (!a || a->abi != here.abi || a->options_bytes != here.options_bytes || a->response_bytes != here.response_bytes ||
        a->transfer_bytes != here.transfer_bytes || !a->make)
      throw Error(what + ": libsparsecast_curl.so is from another sparsecast build (rebuild it)");
    return a;
  }();
  std::string error;
  HttpTransport* transport = api->make(options, &error);
  if (!transport) throw Error(error.empty() ? std::string("libcurl could not start") : error);
  return std::shared_ptr<HttpTransport>(transport);
}

}  // namespace sparsecast::zarr
