#pragma once
// Where a Zarr store's keys (metadata files, chunks, byte ranges of shards) are read from, behind
// one interface (after Neuroglancer's chunk sources): a local directory (LocalStore,
// chunk_store.cpp) or an http:// / https:// URL (http_store.cpp, libcurl). A key is the full
// location of one object -- a path, or a URL -- made with join(); the Zarr reader (zarr_open,
// zarr_metadata, zarr_source) reads nothing else.
//
// Reads are asynchronous: submit() returns a Request at once and wait() gives its bytes. A Request
// dropped, or cancel()ed, before it is done is cancelled (a remote transfer not yet started is
// never sent, one in flight is stopped), so a reader that no longer needs a chunk -- a row that
// failed, the streaming engine's bricks that left the view -- lets go of it by dropping its handle.
#include <algorithm>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace sparsecast::zarr {

struct ReadRequest {
  std::string key;          // a path or a URL (ChunkStore::join)
  std::string what;         // how errors name the object ("'…/c/0/0/0' (chunk c/0/0/0)")
  // The byte range: [offset, offset + length), or with `suffix` the last `length` bytes; a
  // length of UINT64_MAX (and no suffix) is the whole object.
  uint64_t offset = 0, length = UINT64_MAX;
  bool suffix = false;
  // A longer object (whole reads) or range is an Error naming `what`: what a chunk can be at most.
  uint64_t max_bytes = UINT64_MAX;
  // A whole-object read of more than max_bytes says this after "what is N bytes, more than" (e.g.
  // "any encoding of the chunk's 4096"); empty: the number of bytes.
  std::string limit_text;
  // Whether an HTTP store keeps the answer in its cache: false for a chunk that its reader decodes
  // once and keeps decoded (zarr_bricks, zarr_source), so that its stored bytes are not held twice.
  bool cache = true;
};

struct ReadResult {
  bool missing = false;        // no such object: a chunk or shard that reads as the fill value
  std::vector<uint8_t> bytes;  // the range asked for (fewer bytes only where the object ends first)
  uint64_t object_size = 0;    // the whole object's size (a shard's, for its index and inner chunks)
};

class Request {
 public:
  virtual ~Request() = default;
  // Blocks until the read is done: its result, or an Error (one line naming the object).
  virtual ReadResult wait() = 0;
  // Stops the read; wait() then throws. Dropping the handle does the same.
  virtual void cancel() = 0;
};

struct HttpOptions {
  double connect_timeout_s = 10;  // per connection
  double timeout_s = 30;          // per request, the whole transfer (a body that never ends)
  // Requests in flight at once (a browser's per-host limit; python's http.server, with its listen
  // backlog of 5, drops connections past about that many for a second).
  int max_concurrent = 6;
  // Where the server keeps connections alive (an answer came over a reused connection), one more
  // request may be in flight for each such answer, up to this many: new connections are then
  // opened a few at a time, and a server of one connection per request (python's http.server,
  // HTTP/1.0) stays at max_concurrent. With 50 ms a request, 600 requests take 5 s at 6 in
  // flight and 1 s at 32. --http-connections N fixes both at N.
  int max_concurrent_kept_alive = 32;
  // The most requests ever in flight at once (the transport's cap; a reader ahead sizes by it).
  int most_in_flight() const { return std::max({1, max_concurrent, max_concurrent_kept_alive}); }
  int max_attempts = 4;           // 5xx, dropped connections and time-outs are tried again
  double backoff_s = 0.1;         // before the second try; doubled for each one after
  int max_redirects = 5;
  uint64_t cache_bytes = uint64_t(256) << 20;  // the in-memory LRU cache of answers
  // A server that ignores Range answers with the whole object: accepted (and cached, so that the
  // other inner chunks of a shard are sliced from it) up to this size, which with max_concurrent
  // bounds the memory such answers take.
  uint64_t max_whole_object_bytes = uint64_t(64) << 20;
  bool operator==(const HttpOptions&) const = default;
};

// The options every store opened from now on uses (the --http-timeout option sets timeout_s).
void set_http_options(const HttpOptions& options);
HttpOptions http_options();

class ChunkStore {
 public:
  virtual ~ChunkStore() = default;
  // The key of `name` (a relative path, '/'-separated) below the key `base`.
  virtual std::string join(const std::string& base, const std::string& name) const = 0;
  // The parent of `base` (a directory or URL path one level up), "" when it has none.
  virtual std::string parent(const std::string& base) const = 0;
  // The last component of `base` ("0" of ".../group/0/").
  virtual std::string name(const std::string& base) const = 0;
  virtual std::unique_ptr<Request> submit(ReadRequest request) = 0;
  // Whether the object `key` exists (a metadata file's name, even when it is not readable).
  virtual bool exists(const std::string& key) = 0;
  // A small JSON metadata file (at most kMaxJsonBytes), parsed, or nullopt when it does not exist.
  virtual std::optional<nlohmann::json> read_json(const std::string& key) = 0;
  // Metadata files about to be asked for (exists, read_json), some perhaps absent: an HTTP store
  // reads them all at once through its pool of concurrent requests into its cache (404s too), so
  // that the reads one after the other that follow cost no round trip each (an OME-Zarr group of
  // 4 levels: 16 probes, 0.8 s at 50 ms a request). Errors are left for those reads to report.
  // A local store reads nothing ahead.
  virtual void prefetch_json(const std::vector<std::string>& keys) { (void)keys; }
  // The metadata files a Zarr node at `path` may have (v3 zarr.json; v2 .zarray, .zgroup, .zattrs).
  void prefetch_node(const std::vector<std::string>& paths) {
    std::vector<std::string> keys;
    for (const std::string& p : paths)
      for (const char* n : {"zarr.json", ".zarray", ".zgroup", ".zattrs"}) keys.push_back(join(p, n));
    prefetch_json(keys);
  }

  ReadResult read(ReadRequest request) { return submit(std::move(request))->wait(); }
};

// http:// or https:// (case-insensitive scheme).
bool is_url(const std::string& location);
// The store `location` lives in: an HttpStore for a URL, else the local file system.
std::shared_ptr<ChunkStore> open_store(const std::string& location);
std::shared_ptr<ChunkStore> local_store();

// The transport under an HTTP store, replaceable for tests and the fuzzer (fuzz_zarr_http): one
// GET, with Range when `range` is not empty, answered by calling `done` exactly once (from any
// thread) unless cancelled first.
struct HttpResponse {
  // 0: no HTTP answer (`error` says why); `retryable`: a dropped connection or a time-out.
  long status = 0;
  bool retryable = false;
  bool timed_out = false;
  bool too_large = false;  // the body passed the request's limit and was cut off
  std::string error;
  std::string content_range, content_encoding;
  std::vector<uint8_t> body;
};
struct HttpTransfer {
  std::string url, range;
  uint64_t max_body = UINT64_MAX;
};
class HttpTransport {
 public:
  virtual ~HttpTransport() = default;
  // Starts `t` no earlier than `delay_s` from now; `done` is called once with the answer.
  // The returned id cancels it (cancel: done is then never called).
  virtual uint64_t start(HttpTransfer t, double delay_s, std::function<void(HttpResponse)> done) = 0;
  virtual void cancel(uint64_t id) = 0;
};
std::shared_ptr<HttpTransport> curl_transport(const HttpOptions& options);
std::shared_ptr<ChunkStore> http_store(std::shared_ptr<HttpTransport> transport, const HttpOptions& options);

}  // namespace sparsecast::zarr
