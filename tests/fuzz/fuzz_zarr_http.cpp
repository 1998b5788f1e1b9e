// Fuzzes the remote chunk path: the Zarr reader over the HTTP chunk store (io/http_store.cpp)
// through a fake transport whose answers are the fuzz input -- status, Content-Range,
// Content-Encoding, transport failures and bodies of any length -- so the interpretation of
// answers (missing, retried, refused, ranges checked against the shard) is fuzzed without a network.
//   byte 0: bit 0 set: the metadata is zarr.json (v3), else .zarray (v2)
//   bytes 1-2: the metadata's length (little-endian), then the metadata text
//   then one answer per chunk or shard request, each: a status selector, flags, a body length
//   (2 bytes) and the body; when the input is spent every request is answered 404.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "util/error.hpp"
#include "io/chunk_store.hpp"
#include "io/slab_source.hpp"
#include "fuzz_common.hpp"

namespace {

using namespace sparsecast::zarr;

class FakeTransport : public HttpTransport {
 public:
  FakeTransport(const uint8_t* data, size_t size, std::string meta, bool v3)
      : p_(data), n_(size), meta_(std::move(meta)), v3_(v3) {}
  uint64_t start(HttpTransfer t, double, std::function<void(HttpResponse)> done) override {
    HttpResponse r;
    const std::string name = t.url.substr(t.url.rfind('/') + 1);
    if (name == ".zarray" || name == "zarr.json" || name == ".zattrs" || name == ".zgroup") {
      const bool ours = v3_ ? name == "zarr.json" : name == ".zarray";
      r.status = ours ? 200 : 404;
      if (ours) r.body.assign(meta_.begin(), meta_.end());
    } else if (n_ < 4) {
      r.status = 404;
    } else {
      static const long statuses[] = {200, 206, 206, 206, 404, 503, 403, 416, 500, 401, 200, 0, 0, 302, 206, 200};
      const uint8_t sel = p_[0], flags = p_[1];
      size_t len = size_t(p_[2]) | size_t(p_[3]) << 8;
      p_ += 4, n_ -= 4;
      len = std::min(len, n_);
      r.body.assign(p_, p_ + len);
      p_ += len, n_ -= len;
      r.status = statuses[sel & 15];
      if (r.status == 0) {
        r.retryable = flags & 1;
        r.timed_out = flags & 2;
        r.error = "fake transport error";
      }
      if (flags & 4) r.content_encoding = "gzip";
      if (flags & 8) r.too_large = true;
      if (r.status == 206 || r.status == 416) {
        // A Content-Range that fits the request, with an object size from the flags, unless
        // bit 4 asks for one made of the body's first bytes.
        const uint64_t total = r.body.size() + uint64_t(sel >> 4) * 1000 + (flags >> 5);
        uint64_t first = 0;
        if (!t.range.empty() && t.range[0] == '-') first = total - r.body.size();
        else if (!t.range.empty()) first = std::stoull(t.range);
        if (flags & 16) r.content_range.assign(r.body.begin(), r.body.begin() + std::min<size_t>(r.body.size(), 24));
        else if (r.status == 416) r.content_range = "bytes */" + std::to_string(total);
        else r.content_range = "bytes " + std::to_string(first) + "-" + std::to_string(first + r.body.size() - 1) + "/" +
                               std::to_string(total);
      }
    }
    done(std::move(r));
    return ++id_;
  }
  void cancel(uint64_t) override {}

 private:
  const uint8_t* p_;
  size_t n_;
  std::string meta_;
  bool v3_;
  uint64_t id_ = 0;
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 3) return 0;
  const bool v3 = data[0] & 1;
  const size_t meta = std::min<size_t>(size_t(data[1]) | size_t(data[2]) << 8, size - 3);
  const std::string text(reinterpret_cast<const char*>(data + 3), meta);
  HttpOptions options;
  options.backoff_s = 0;
  options.cache_bytes = 1 << 20;
  options.max_whole_object_bytes = 1 << 20;
  auto transport = std::make_shared<FakeTransport>(data + 3 + meta, size - 3 - meta, text, v3);
  try {
    auto source = sparsecast::open_zarr_source(http_store(transport, options), "http://fuzz/a.zarr", {});
    fuzz_read_bounded_slices(*source, false);
  } catch (const sparsecast::Error&) {
  }
  return 0;
}
