// The libcurl transport of the HTTP chunk store, in a module of its own (io/curl_module.hpp says
// why): one worker thread drives a curl multi handle with at most max_concurrent transfers at once (the rest wait in a queue, each no earlier than
// its backoff allows); connections are kept alive and reused by the multi handle, and each answer
// that came over a reused connection allows one more transfer at once, up to
// max_concurrent_kept_alive (a server that closes every connection stays at max_concurrent). Every transfer
// has connect and total time-outs, follows at most max_redirects redirects (http and https only,
// never to file:// or another protocol), asks for no content coding and decodes none (so a gzip
// bomb is never inflated), and is cut off as soon as its body passes its limit. A cancelled
// transfer is removed from the multi handle at the worker's next turn (at most 50 ms).
#include <curl/curl.h>
#include <strings.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <deque>
#include <mutex>
#include <thread>
#include <unordered_map>
#include <unordered_set>

#include "util/error.hpp"
#include "io/chunk_store.hpp"
#include "io/curl_module.hpp"

namespace sparsecast::zarr {
namespace {

using Clock = std::chrono::steady_clock;

struct Job {
  uint64_t id = 0;
  HttpTransfer t;
  Clock::time_point not_before;
  std::function<void(HttpResponse)> done;
  CURL* easy = nullptr;
  HttpResponse resp;
  char error[CURL_ERROR_SIZE] = {};
};

size_t on_body(char* data, size_t, size_t n, void* user) {
  Job& j = *static_cast<Job*>(user);
  // body.size() <= max_body before, so the subtraction does not wrap.
  if (n > j.t.max_body - j.resp.body.size()) {
    j.resp.too_large = true;
    return 0;  // CURLE_WRITE_ERROR: the transfer stops here
  }
  j.resp.body.insert(j.resp.body.end(), data, data + n);
  return n;
}

size_t on_header(char* data, size_t, size_t n, void* user) {
  Job& j = *static_cast<Job*>(user);
  std::string line(data, n);
  while (!line.empty() && (line.back() == '\r' || line.back() == '\n')) line.pop_back();
  // Each answer of a redirect chain starts with its status line: only the last one's headers count.
  if (line.rfind("HTTP/", 0) == 0) {
    j.resp.content_range.clear();
    j.resp.content_encoding.clear();
    return n;
  }
  const size_t colon = line.find(':');
  if (colon == std::string::npos) return n;
  const std::string name = line.substr(0, colon);
  std::string value = line.substr(colon + 1);
  while (!value.empty() && value.front() == ' ') value.erase(0, 1);
  if (strcasecmp(name.c_str(), "content-range") == 0) j.resp.content_range = value;
  else if (strcasecmp(name.c_str(), "content-encoding") == 0) j.resp.content_encoding = value;
  else if (strcasecmp(name.c_str(), "content-length") == 0) {
    // Refused before its body is read when it says it is too long.
    const unsigned long long length = std::strtoull(value.c_str(), nullptr, 10);
    long code = 0;
    curl_easy_getinfo(j.easy, CURLINFO_RESPONSE_CODE, &code);
    if (code >= 200 && code < 300 && length > j.t.max_body) {
      j.resp.too_large = true;
      return 0;
    }
  }
  return n;
}

class CurlTransport : public HttpTransport {
 public:
  explicit CurlTransport(const HttpOptions& o) : options_(o) {
    static std::once_flag once;
    std::call_once(once, [] { curl_global_init(CURL_GLOBAL_DEFAULT); });
    multi_ = curl_multi_init();
    if (!multi_) throw Error("libcurl could not start (curl_multi_init)");
    limit_ = std::max(1, options_.max_concurrent);
    cap_ = options_.most_in_flight();
    curl_multi_setopt(multi_, CURLMOPT_MAX_TOTAL_CONNECTIONS, long(cap_));
    curl_multi_setopt(multi_, CURLMOPT_MAXCONNECTS, long(cap_));
    worker_ = std::thread([this] { run(); });
  }
  ~CurlTransport() override {
    {
      std::lock_guard lock(m_);
      stop_ = true;
    }
    curl_multi_wakeup(multi_);
    // The last owner may let go from an answer's callback, on the worker itself: it then returns
    // after its callbacks without touching this object again (gone_).
    if (std::this_thread::get_id() == worker_.get_id()) {
      *gone_ = true;
      worker_.detach();
    } else {
      worker_.join();
    }
    for (auto& [id, job] : active_) {
      curl_multi_remove_handle(multi_, job->easy);
      curl_easy_cleanup(job->easy);
    }
    curl_multi_cleanup(multi_);
  }

  uint64_t start(HttpTransfer t, double delay_s, std::function<void(HttpResponse)> done) override {
    auto job = std::make_unique<Job>();
    job->t = std::move(t);
    job->done = std::move(done);
    job->not_before = Clock::now() + std::chrono::microseconds(int64_t(std::max(0.0, delay_s) * 1e6));
    uint64_t id;
    {
      std::lock_guard lock(m_);
      id = job->id = ++next_id_;
      queue_.push_back(std::move(job));
    }
    curl_multi_wakeup(multi_);
    return id;
  }

  void cancel(uint64_t id) override {
    {
      std::lock_guard lock(m_);
      cancelled_.insert(id);
    }
    curl_multi_wakeup(multi_);
  }

 private:
  CURL* make_easy(Job& j) {
    CURL* e = curl_easy_init();
    if (!e) return nullptr;
    const auto ms = [](double s) { return long(std::max(1.0, s * 1000)); };
    curl_easy_setopt(e, CURLOPT_URL, j.t.url.c_str());
    curl_easy_setopt(e, CURLOPT_NOSIGNAL, 1L);
    curl_easy_setopt(e, CURLOPT_PROTOCOLS_STR, "http,https");
    curl_easy_setopt(e, CURLOPT_REDIR_PROTOCOLS_STR, "http,https");
    curl_easy_setopt(e, CURLOPT_FOLLOWLOCATION, 1L);
    curl_easy_setopt(e, CURLOPT_MAXREDIRS, long(options_.max_redirects));
    curl_easy_setopt(e, CURLOPT_CONNECTTIMEOUT_MS, ms(std::min(options_.connect_timeout_s, options_.timeout_s)));
    curl_easy_setopt(e, CURLOPT_TIMEOUT_MS, ms(options_.timeout_s));
    curl_easy_setopt(e, CURLOPT_HTTP_CONTENT_DECODING, 0L);  // and no Accept-Encoding is sent
    curl_easy_setopt(e, CURLOPT_USERAGENT, "sparsecast/0.1");
    if (!j.t.range.empty()) curl_easy_setopt(e, CURLOPT_RANGE, j.t.range.c_str());
    curl_easy_setopt(e, CURLOPT_WRITEFUNCTION, on_body);
    curl_easy_setopt(e, CURLOPT_WRITEDATA, &j);
    curl_easy_setopt(e, CURLOPT_HEADERFUNCTION, on_header);
    curl_easy_setopt(e, CURLOPT_HEADERDATA, &j);
    curl_easy_setopt(e, CURLOPT_ERRORBUFFER, j.error);
    curl_easy_setopt(e, CURLOPT_PRIVATE, &j);
    return e;
  }

  static HttpResponse response_of(Job& j, CURLcode code) {
    HttpResponse r = std::move(j.resp);
    if (code == CURLE_OK) {
      curl_easy_getinfo(j.easy, CURLINFO_RESPONSE_CODE, &r.status);
      return r;
    }
    r.status = 0;
    r.body.clear();
    if (r.too_large) return r;
    r.error = j.error[0] ? std::string(j.error) : curl_easy_strerror(code);
    switch (code) {
      case CURLE_OPERATION_TIMEDOUT: r.timed_out = r.retryable = true; break;
      case CURLE_COULDNT_CONNECT: case CURLE_RECV_ERROR: case CURLE_SEND_ERROR: case CURLE_GOT_NOTHING:
      case CURLE_PARTIAL_FILE: r.retryable = true; break;
      default: break;
    }
    return r;
  }

  void run() {
    const std::shared_ptr<std::atomic<bool>> gone = gone_;
    std::vector<std::pair<std::function<void(HttpResponse)>, HttpResponse>> finished;
    for (;;) {
      Clock::time_point next = Clock::now() + std::chrono::milliseconds(50);
      {
        std::lock_guard lock(m_);
        if (stop_) return;
        // Cancelled: dropped from the queue, or stopped in flight; `done` is not called.
        for (uint64_t id : cancelled_) {
          if (auto it = active_.find(id); it != active_.end()) {
            curl_multi_remove_handle(multi_, it->second->easy);
            curl_easy_cleanup(it->second->easy);
            active_.erase(it);
          } else {
            std::erase_if(queue_, [id](const std::unique_ptr<Job>& j) { return j->id == id; });
          }
        }
        cancelled_.clear();
        const Clock::time_point now = Clock::now();
        for (auto it = queue_.begin(); it != queue_.end() && int(active_.size()) < limit_;) {
          if ((*it)->not_before > now) {
            next = std::min(next, (*it)->not_before);
            ++it;
            continue;
          }
          std::unique_ptr<Job> job = std::move(*it);
          it = queue_.erase(it);
          job->easy = make_easy(*job);
          if (!job->easy) {
            HttpResponse r;
            r.error = "libcurl could not start a transfer";
            finished.emplace_back(std::move(job->done), std::move(r));
            continue;
          }
          curl_multi_add_handle(multi_, job->easy);
          const uint64_t id = job->id;
          active_.emplace(id, std::move(job));
        }
        int running = 0;
        curl_multi_perform(multi_, &running);
        int left = 0;
        while (CURLMsg* msg = curl_multi_info_read(multi_, &left)) {
          if (msg->msg != CURLMSG_DONE) continue;
          Job* j = nullptr;
          curl_easy_getinfo(msg->easy_handle, CURLINFO_PRIVATE, &j);
          HttpResponse r = response_of(*j, msg->data.result);
          long connects = 1;
          if (msg->data.result == CURLE_OK && curl_easy_getinfo(j->easy, CURLINFO_NUM_CONNECTS, &connects) == CURLE_OK &&
              connects == 0)
            limit_ = std::min(cap_, limit_ + 1);  // answered over a kept-alive connection
          if (msg->data.result == CURLE_TOO_MANY_REDIRECTS)
            r.error = "more than " + std::to_string(options_.max_redirects) + " redirects";
          curl_multi_remove_handle(multi_, j->easy);
          curl_easy_cleanup(j->easy);
          finished.emplace_back(std::move(j->done), std::move(r));
          active_.erase(j->id);
        }
      }
      // Outside the lock: an answer may start the next try at once.
      // A finished transfer frees a slot (and its callback may queue a retry): no wait then.
      const bool any = !finished.empty();
      for (auto& [done, r] : finished) done(std::move(r));
      finished.clear();
      if (*gone) return;
      if (any) continue;
      const auto wait = std::chrono::duration_cast<std::chrono::milliseconds>(next - Clock::now()).count();
      curl_multi_poll(multi_, nullptr, 0, int(std::clamp<int64_t>(wait, 0, 50)), nullptr);
    }
  }

  HttpOptions options_;
  CURLM* multi_ = nullptr;
  int limit_ = 1, cap_ = 1;  // transfers at once now, and at most (the worker's, under m_)
  std::mutex m_;
  bool stop_ = false;
  uint64_t next_id_ = 0;
  std::deque<std::unique_ptr<Job>> queue_;
  std::unordered_map<uint64_t, std::unique_ptr<Job>> active_;
  std::unordered_set<uint64_t> cancelled_;
  std::shared_ptr<std::atomic<bool>> gone_ = std::make_shared<std::atomic<bool>>(false);
  std::thread worker_;
};

HttpTransport* make_transport(const HttpOptions& options, std::string* error) {
  // Nothing thrown crosses into the program: the reason comes back as text.
  try {
    return new CurlTransport(options);
  } catch (const std::exception& e) {
    *error = e.what();
  }
  return nullptr;
}

const CurlModuleApi kApi{kCurlModuleAbi, sizeof(HttpOptions), sizeof(HttpResponse), sizeof(HttpTransfer), &make_transport};

}  // namespace
}  // namespace sparsecast::zarr

extern "C" __attribute__((visibility("default"))) const sparsecast::zarr::CurlModuleApi* sparsecast_curl_api() {
  return &sparsecast::zarr::kApi;
}
