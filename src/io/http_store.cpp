// The HTTP chunk store: keys are URLs, read through an HttpTransport (curl_transport.cpp, or a
// fake one in tests and fuzz_zarr_http). Here is what an answer means -- 404 a missing object
// (the fill value, as the Zarr spec reads a missing chunk), 5xx, 429, 408, dropped connections
// and time-outs tried again after an exponential backoff, any other status a one-line error,
// 206 checked against the range asked, 200 to a range request (a server without Range support)
// sliced and cached whole -- and the bounded LRU cache of answers.
#include <algorithm>
#include <condition_variable>
#include <cstring>
#include <list>
#include <mutex>
#include <unordered_map>

#include "util/error.hpp"
#include "util/json_input.hpp"
#include "io/chunk_store.hpp"

namespace sparsecast::zarr {
namespace {

struct Cached {
  bool missing = false;
  std::shared_ptr<const std::vector<uint8_t>> bytes;
  uint64_t object_size = 0;
};

// Answers by key ("URL#range"), least recently used dropped first, at most `capacity` bytes of
// bodies (an entry larger than the capacity is not kept).
class LruCache {
 public:
  explicit LruCache(uint64_t capacity) : capacity_(capacity) {}
  std::optional<Cached> get(const std::string& key) {
    std::lock_guard lock(m_);
    auto it = map_.find(key);
    if (it == map_.end()) return std::nullopt;
    order_.splice(order_.begin(), order_, it->second);
    return it->second->second;
  }
  void put(const std::string& key, Cached value) {
    const uint64_t size = value.bytes ? value.bytes->size() : 0;
    if (size > capacity_) return;
    std::lock_guard lock(m_);
    if (auto it = map_.find(key); it != map_.end()) {
      used_ -= it->second->second.bytes ? it->second->second.bytes->size() : 0;
      order_.erase(it->second);
      map_.erase(it);
    }
    order_.emplace_front(key, std::move(value));
    map_[key] = order_.begin();
    used_ += size;
    while (used_ > capacity_ && !order_.empty()) {
      auto& last = order_.back();
      used_ -= last.second.bytes ? last.second.bytes->size() : 0;
      map_.erase(last.first);
      order_.pop_back();
    }
  }

 private:
  std::mutex m_;
  uint64_t capacity_, used_ = 0;
  std::list<std::pair<std::string, Cached>> order_;
  std::unordered_map<std::string, std::list<std::pair<std::string, Cached>>::iterator> map_;
};

std::string lower(std::string s) {
  for (char& c : s) c = char(std::tolower(uint8_t(c)));
  return s;
}

// "bytes FIRST-LAST/TOTAL" (RFC 9110 14.4); false for anything else, "*" totals included.
bool parse_content_range(const std::string& text, uint64_t& first, uint64_t& last, uint64_t& total) {
  unsigned long long a = 0, b = 0, t = 0;
  char tail = 0;
  if (std::sscanf(text.c_str(), " bytes %llu-%llu/%llu%c", &a, &b, &t, &tail) < 3) return false;
  if (tail != 0 && !std::isspace(uint8_t(tail))) return false;
  if (a > b || b >= t) return false;
  first = a, last = b, total = t;
  return true;
}

// "bytes */TOTAL" of a 416 answer.
bool parse_unsatisfied_range(const std::string& text, uint64_t& total) {
  unsigned long long t = 0;
  if (std::sscanf(text.c_str(), " bytes */%llu", &t) != 1) return false;
  total = t;
  return true;
}

struct State {
  std::mutex m;
  std::condition_variable cv;
  bool done = false, cancelled = false;
  std::string error;
  ReadResult result;
  uint64_t transfer = 0;  // the transport's id of the try in flight
  int attempt = 0;
};

class HttpStore;

class HttpRequest : public Request {
 public:
  HttpRequest(std::shared_ptr<State> state, std::shared_ptr<HttpTransport> transport)
      : state_(std::move(state)), transport_(std::move(transport)) {}
  ~HttpRequest() override { cancel(); }
  ReadResult wait() override {
    std::unique_lock lock(state_->m);
    state_->cv.wait(lock, [&] { return state_->done; });
    if (!state_->error.empty()) throw Error(state_->error);
    return std::move(state_->result);
  }
  void cancel() override {
    uint64_t id = 0;
    {
      std::lock_guard lock(state_->m);
      if (state_->done) return;
      state_->done = state_->cancelled = true;
      state_->error = "the read was cancelled";
      id = state_->transfer;
    }
    state_->cv.notify_all();
    if (transport_ && id) transport_->cancel(id);
  }

 private:
  std::shared_ptr<State> state_;
  std::shared_ptr<HttpTransport> transport_;
};

class HttpStore : public ChunkStore, public std::enable_shared_from_this<HttpStore> {
 public:
  HttpStore(std::shared_ptr<HttpTransport> transport, const HttpOptions& options)
      : transport_(std::move(transport)), options_(options), cache_(options.cache_bytes) {}

  std::string join(const std::string& base, const std::string& name) const override {
    std::string b = base;
    while (!b.empty() && b.back() == '/') b.pop_back();
    return b + "/" + name;
  }
  std::string parent(const std::string& base) const override {
    std::string b = base;
    while (!b.empty() && b.back() == '/') b.pop_back();
    const size_t scheme = b.find("://");
    const size_t path = scheme == std::string::npos ? std::string::npos : b.find('/', scheme + 3);
    if (path == std::string::npos) return "";  // "http://host": no parent
    return b.substr(0, b.rfind('/'));
  }
  std::string name(const std::string& base) const override {
    std::string b = base;
    while (!b.empty() && b.back() == '/') b.pop_back();
    const size_t slash = b.rfind('/');
    return slash == std::string::npos ? b : b.substr(slash + 1);
  }

  std::unique_ptr<Request> submit(ReadRequest r) override {
    auto state = std::make_shared<State>();
    if (auto hit = from_cache(r)) {
      state->done = true;
      state->result = std::move(*hit);
      return std::make_unique<HttpRequest>(state, nullptr);
    }
    auto req = std::make_shared<ReadRequest>(std::move(r));
    start(state, req, 0);
    return std::make_unique<HttpRequest>(state, transport_);
  }

  // A GET of the object (cached, so that reading it next costs nothing): metadata files are small.
  bool exists(const std::string& key) override { return !read(json_request(key)).missing; }
  // The same requests as exists/read_json (the same cache key), all submitted before any is
  // waited for; an answer that fails is not cached, and the read that follows reports it.
  void prefetch_json(const std::vector<std::string>& keys) override {
    std::vector<std::unique_ptr<Request>> pending;
    for (const std::string& k : keys) pending.push_back(submit(json_request(k)));
    for (auto& p : pending) {
      try {
        p->wait();
      } catch (const Error&) {
      }
    }
  }
  std::optional<nlohmann::json> read_json(const std::string& key) override {
    ReadResult res = read(json_request(key));
    if (res.missing) return std::nullopt;
    return parse_json(std::string(res.bytes.begin(), res.bytes.end()), "'" + key + "'");
  }

 private:
  static ReadRequest json_request(const std::string& key) {
    ReadRequest r;
    r.key = key;
    r.what = "'" + key + "'";
    r.max_bytes = kMaxJsonBytes;
    r.limit_text = std::to_string(kMaxJsonBytes >> 20) + " MiB (at most that much JSON is read)";
    return r;
  }
  static bool whole(const ReadRequest& r) { return !r.suffix && r.length == UINT64_MAX; }
  static std::string range_of(const ReadRequest& r) {
    if (whole(r)) return "";
    if (r.suffix) return "-" + std::to_string(r.length);
    return std::to_string(r.offset) + "-" + std::to_string(r.offset + r.length - 1);
  }
  static std::string cache_key(const ReadRequest& r) { return r.key + "#" + range_of(r); }

  // The range of `r` cut out of a whole object of `size` bytes.
  static ReadResult slice(const ReadRequest& r, const uint8_t* data, uint64_t size) {
    ReadResult out;
    out.object_size = size;
    uint64_t offset = r.offset, length = r.length;
    if (r.suffix) {
      length = std::min(length, size);
      offset = size - length;
    } else {
      length = offset >= size ? 0 : std::min(length, size - offset);
    }
    out.bytes.assign(data + offset, data + offset + length);
    return out;
  }

  std::optional<ReadResult> from_cache(const ReadRequest& r) {
    bool exact = true;
    auto hit = cache_.get(cache_key(r));
    if (!hit && !whole(r)) {
      hit = cache_.get(r.key + "#");  // a whole object serves its ranges
      exact = false;
    }
    if (!hit) return std::nullopt;
    ReadResult out;
    out.missing = hit->missing;
    out.object_size = hit->object_size;
    if (hit->missing) return out;
    if (whole(r) && hit->bytes->size() > r.max_bytes) return std::nullopt;  // asked again: the error
    if (exact) {
      out.bytes = *hit->bytes;
      return out;
    }
    return slice(r, hit->bytes->data(), hit->bytes->size());
  }

  void start(const std::shared_ptr<State>& state, const std::shared_ptr<ReadRequest>& r, double delay) {
    HttpTransfer t;
    t.url = r->key;
    t.range = range_of(*r);
    // A whole read is at most what the object can be; a range may come back whole from a server
    // without Range support, up to max_whole_object_bytes.
    t.max_body = whole(*r) ? r->max_bytes : std::max(r->length, options_.max_whole_object_bytes);
    std::weak_ptr<HttpStore> self = weak_from_this();
    {
      std::lock_guard lock(state->m);
      if (state->done) return;
      ++state->attempt;
    }
    // Not under the state's lock: a transport may answer from start() itself (the fuzzer's does).
    const uint64_t id = transport_->start(std::move(t), delay, [self, state, r](HttpResponse resp) {
      if (auto store = self.lock()) store->answer(state, r, std::move(resp));
      else finish(state, {}, "internal error: the store closed during a read");
    });
    bool cancelled;
    {
      std::lock_guard lock(state->m);
      state->transfer = id;
      cancelled = state->cancelled;
    }
    if (cancelled) transport_->cancel(id);  // cancelled while it was being started
  }

  static void finish(const std::shared_ptr<State>& state, ReadResult result, std::string error) {
    {
      std::lock_guard lock(state->m);
      if (state->done) return;
      state->done = true;
      state->result = std::move(result);
      state->error = std::move(error);
    }
    state->cv.notify_all();
  }

  // Tries again after the backoff, or fails with `why` once the tries are spent.
  void retry(const std::shared_ptr<State>& state, const std::shared_ptr<ReadRequest>& r, const std::string& why,
             bool timed_out = false) {
    int attempt;
    {
      std::lock_guard lock(state->m);
      if (state->done) return;
      attempt = state->attempt;
    }
    // A time-out has waited long already: tried twice at most.
    if (attempt >= (timed_out ? std::min(2, options_.max_attempts) : options_.max_attempts)) {
      finish(state, {}, r->what + ": " + why + " (" + std::to_string(attempt) + " tries)");
      return;
    }
    // 0.1 s, 0.2 s, 0.4 s, ...: attempt is at most max_attempts, so the shift is small.
    start(state, r, options_.backoff_s * double(uint64_t(1) << std::min(attempt - 1, 20)));
  }

  void answer(const std::shared_ptr<State>& state, const std::shared_ptr<ReadRequest>& r, HttpResponse resp) {
    const ReadRequest& q = *r;
    const std::string& what = q.what;
    if (resp.too_large) {
      if (whole(q))
        finish(state, {}, what + " is more than " + std::to_string(q.max_bytes) + " bytes" +
                              (q.limit_text.empty() ? "" : ", more than " + q.limit_text));
      else
        finish(state, {}, what + ": the server sent more than " + std::to_string(options_.max_whole_object_bytes) +
                              " bytes for a range of " + std::to_string(q.length) +
                              " (a server without Range support may send a shard whole up to that size)");
      return;
    }
    if (resp.status == 0) {
      if (resp.retryable) {
        retry(state, r, resp.timed_out ? "no complete answer within the time-out (--http-timeout)" : resp.error,
              resp.timed_out);
      } else {
        finish(state, {}, what + ": " + resp.error);
      }
      return;
    }
    const long s = resp.status;
    if (s == 404 || s == 410) {
      ReadResult missing;
      missing.missing = true;
      cache_.put(cache_key(q), Cached{true, nullptr, 0});
      finish(state, std::move(missing), "");
      return;
    }
    if (s >= 500 || s == 429 || s == 408) {
      retry(state, r, "the server answered HTTP " + std::to_string(s));
      return;
    }
    if (s != 200 && s != 206 && s != 416) {
      finish(state, {}, what + ": the server answered HTTP " + std::to_string(s) +
                            (s == 401 || s == 403 ? " (access denied; only 404 reads as a missing chunk)" : ""));
      return;
    }
    // The stored bytes are read as they are: curl asks for no content coding, so one sent anyway
    // (a gzip body that would grow without bound when decoded) is refused, not decoded.
    const std::string enc = lower(resp.content_encoding);
    if (!enc.empty() && enc != "identity") {
      finish(state, {}, what + ": the server sent Content-Encoding \"" + resp.content_encoding +
                            "\", which was not asked for");
      return;
    }
    if (s == 200) {
      const uint64_t size = resp.body.size();
      if (whole(q)) {
        ReadResult out;
        out.object_size = size;
        out.bytes = std::move(resp.body);
        if (q.cache) cache_.put(cache_key(q), Cached{false, std::make_shared<const std::vector<uint8_t>>(out.bytes), size});
        finish(state, std::move(out), "");
        return;
      }
      // The whole object for a range: cached whole so that its other ranges are sliced from it.
      auto bytes = std::make_shared<const std::vector<uint8_t>>(std::move(resp.body));
      ReadResult out = slice(q, bytes->data(), size);
      cache_.put(q.key + "#", Cached{false, bytes, size});
      finish(state, std::move(out), "");
      return;
    }
    if (whole(q)) {
      finish(state, {}, what + ": the server answered HTTP " + std::to_string(s) + " to a request without a range");
      return;
    }
    uint64_t first = 0, last = 0, total = 0;
    if (s == 416) {
      // Nothing of the range exists: an object shorter than the range (a shard smaller than its
      // index), which the reader reports with the object's size.
      if (!parse_unsatisfied_range(resp.content_range, total)) {
        finish(state, {}, what + ": the server answered HTTP 416 without the object's size");
        return;
      }
      ReadResult out;
      out.object_size = total;
      finish(state, std::move(out), "");
      return;
    }
    if (!parse_content_range(resp.content_range, first, last, total)) {
      finish(state, {}, what + ": the server's Content-Range \"" + resp.content_range +
                            "\" is not \"bytes FIRST-LAST/TOTAL\"");
      return;
    }
    // What the range should have been for an object of `total` bytes (RFC 9110 14.1.2: a suffix
    // longer than the object is the whole object; a range past the end shortened to it).
    uint64_t want_first = q.offset, want_last = 0;
    if (q.suffix) want_first = total > q.length ? total - q.length : 0;
    want_last = q.suffix ? total - 1 : std::min(total - 1, q.offset + q.length - 1);
    if (first != want_first || last != want_last || resp.body.size() != last - first + 1) {
      finish(state, {}, what + ": the server answered bytes " + std::to_string(first) + "-" + std::to_string(last) +
                            " of " + std::to_string(total) + " with " + std::to_string(resp.body.size()) +
                            " bytes to a request for " + range_of(q));
      return;
    }
    ReadResult out;
    out.object_size = total;
    out.bytes = std::move(resp.body);
    if (q.cache) cache_.put(cache_key(q), Cached{false, std::make_shared<const std::vector<uint8_t>>(out.bytes), total});
    finish(state, std::move(out), "");
  }

  std::shared_ptr<HttpTransport> transport_;
  HttpOptions options_;
  LruCache cache_;
};

}  // namespace

std::shared_ptr<ChunkStore> http_store(std::shared_ptr<HttpTransport> transport, const HttpOptions& options) {
  return std::make_shared<HttpStore>(std::move(transport), options);
}

}  // namespace sparsecast::zarr
