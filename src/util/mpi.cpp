// util/mpi.hpp: OpenMPI where the build found it (SPARSECAST_HAVE_MPI), otherwise one rank.
#include "util/mpi.hpp"

#include <sched.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <thread>

#include "util/error.hpp"

#if SPARSECAST_HAVE_MPI
#include <mpi.h>
#endif

namespace sparsecast::mpi {

namespace {

int env_int(const char* name) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : 0;
}

bool initialised = false;
int my_rank = 0, my_size = 1, my_local_size = 1, my_threads = 0;  // my_threads 0: not computed yet

// This process's CPU mask as bits (bit i of byte i / 8: CPU i), from sched_getaffinity with a set
// grown until the kernel's mask fits (machines of more than 1024 CPUs); where the call fails, every
// CPU the library knows of.
std::vector<uint8_t> own_cpu_mask() {
  for (int cpus = 1024; cpus <= (1 << 20); cpus *= 2) {
    cpu_set_t* set = CPU_ALLOC(cpus);
    if (!set) break;
    const size_t bytes = CPU_ALLOC_SIZE(cpus);
    CPU_ZERO_S(bytes, set);
    if (sched_getaffinity(0, bytes, set) == 0) {
      std::vector<uint8_t> mask(size_t(cpus) / 8, 0);
      for (int i = 0; i < cpus; ++i)
        if (CPU_ISSET_S(i, bytes, set)) mask[size_t(i) / 8] |= uint8_t(1u << (i % 8));
      CPU_FREE(set);
      while (mask.size() > 1 && mask.back() == 0) mask.pop_back();
      return mask;
    }
    CPU_FREE(set);
    if (errno != EINVAL) break;  // EINVAL: the set is smaller than the kernel's mask
  }
  const unsigned n = std::max(1u, std::thread::hardware_concurrency());
  std::vector<uint8_t> mask((n + 7) / 8, 0);
  for (unsigned i = 0; i < n; ++i) mask[i / 8] |= uint8_t(1u << (i % 8));
  return mask;
}

#if SPARSECAST_HAVE_MPI
constexpr size_t kPiece = size_t(1) << 30;  // MPI counts are int: bytes go in pieces of 1 GiB

[[noreturn]] void fail(const char* what, int code) {
  char text[MPI_MAX_ERROR_STRING] = {};
  int n = 0;
  MPI_Error_string(code, text, &n);
  throw Error(std::string(what) + ": " + text);
}
void check(int code, const char* what) {
  if (code != MPI_SUCCESS) fail(what, code);
}
#endif

}  // namespace

bool launched() {
  return env_int("OMPI_COMM_WORLD_SIZE") > 1 || env_int("PMI_SIZE") > 1 || env_int("PMIX_SIZE") > 1 ||
         (std::getenv("PMIX_RANK") && env_int("SLURM_NTASKS") > 1);
}

void init(int* argc, char*** argv) {
  if (!launched()) return;
#if SPARSECAST_HAVE_MPI
  int provided = 0;
  MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
  initialised = true;
  // Errors come back as codes (and are thrown as Error): a rank reports its own failure, in one
  // line, before abort_job ends the others.
  MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
  MPI_File_set_errhandler(MPI_FILE_NULL, MPI_ERRORS_RETURN);
  MPI_Comm_rank(MPI_COMM_WORLD, &my_rank);
  MPI_Comm_size(MPI_COMM_WORLD, &my_size);
  MPI_Comm local = MPI_COMM_NULL;
  if (MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, 0, MPI_INFO_NULL, &local) == MPI_SUCCESS) {
    MPI_Comm_size(local, &my_local_size);
    int me = 0;
    MPI_Comm_rank(local, &me);
    // Every local rank's CPU mask, padded to the longest, for default_threads().
    std::vector<uint8_t> mask = own_cpu_mask();
    int bytes = int(mask.size()), longest = 0;
    std::vector<uint8_t> all;
    if (MPI_Allreduce(&bytes, &longest, 1, MPI_INT, MPI_MAX, local) == MPI_SUCCESS) {
      mask.resize(size_t(longest), 0);
      all.resize(size_t(longest) * size_t(my_local_size));
      if (MPI_Allgather(mask.data(), longest, MPI_BYTE, all.data(), longest, MPI_BYTE, local) == MPI_SUCCESS) {
        auto masks = std::vector<std::vector<uint8_t>>(size_t(my_local_size));
        for (size_t r = 0; r < masks.size(); ++r)
          masks[r].assign(all.begin() + long(r * size_t(longest)), all.begin() + long((r + 1) * size_t(longest)));
        my_threads = fair_share(masks, size_t(me));
      }
    }
    MPI_Comm_free(&local);
  }
#else
  (void)argc, (void)argv;
  throw Error("this sparsecast was built without MPI (SPARSECAST_MPI=OFF or no OpenMPI found), but was started as one of "
              "several ranks: rebuild with libopenmpi-dev installed, or run it without mpirun");
#endif
}

void finalize() {
#if SPARSECAST_HAVE_MPI
  if (initialised) MPI_Finalize();
#endif
  initialised = false;
}

int rank() { return my_rank; }
int size() { return my_size; }
int local_size() { return my_local_size; }

int fair_share(const std::vector<std::vector<uint8_t>>& masks, size_t me) {
  if (me >= masks.size()) return 1;
  // The sum of 1 / k_i in double: at most a few thousand terms, each within 2^-53 of itself, so
  // it is off by under 1e-9; + 1e-6 before the floor counts a whole share that came out a hair
  // low (3 as 2.9999999999) as itself. A share that is not whole is a fraction of denominator
  // lcm(1..local ranks), at least 1 / 360360 > 1e-6 below the next whole number for up to 13
  // ranks a machine; with more, a share within 1e-6 of it may round up: one thread more at worst.
  double share = 0;
  const std::vector<uint8_t>& mine = masks[me];
  for (size_t byte = 0; byte < mine.size(); ++byte)
    for (int bit = 0; bit < 8; ++bit) {
      if (!(mine[byte] >> bit & 1)) continue;
      int holders = 0;
      for (const auto& m : masks) holders += byte < m.size() && (m[byte] >> bit & 1);
      share += 1.0 / holders;  // holders >= 1: my own mask holds the CPU
    }
  return std::max(1, int(share + 1e-6));
}

int default_threads() {
  // Not set by init() (no MPI, or the masks' exchange failed): this process's CPUs over the local ranks.
  if (my_threads == 0) my_threads = std::max(1, fair_share({own_cpu_mask()}, 0) / my_local_size);
  return my_threads;
}

void abort_job(int code) {
  std::fflush(stderr);
#if SPARSECAST_HAVE_MPI
  if (initialised) MPI_Abort(MPI_COMM_WORLD, code);
#endif
  std::_Exit(code);
}

#if SPARSECAST_HAVE_MPI
void barrier() { check(MPI_Barrier(MPI_COMM_WORLD), "MPI_Barrier"); }

void send(int to, int tag, const std::vector<uint8_t>& bytes) {
  uint64_t n = bytes.size();
  check(MPI_Send(&n, 1, MPI_UINT64_T, to, tag, MPI_COMM_WORLD), "MPI_Send");
  for (size_t at = 0; at < bytes.size(); at += kPiece)
    check(MPI_Send(bytes.data() + at, int(std::min(kPiece, bytes.size() - at)), MPI_BYTE, to, tag, MPI_COMM_WORLD),
          "MPI_Send");
}

std::vector<uint8_t> recv(int from, int tag) {
  uint64_t n = 0;
  check(MPI_Recv(&n, 1, MPI_UINT64_T, from, tag, MPI_COMM_WORLD, MPI_STATUS_IGNORE), "MPI_Recv");
  std::vector<uint8_t> bytes(n);
  for (size_t at = 0; at < bytes.size(); at += kPiece)
    check(MPI_Recv(bytes.data() + at, int(std::min(kPiece, bytes.size() - at)), MPI_BYTE, from, tag, MPI_COMM_WORLD,
                   MPI_STATUS_IGNORE),
          "MPI_Recv");
  return bytes;
}

void send_raw(int to, int tag, const void* data, size_t bytes) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t at = 0; at < bytes; at += kPiece)
    check(MPI_Send(p + at, int(std::min(kPiece, bytes - at)), MPI_BYTE, to, tag, MPI_COMM_WORLD), "MPI_Send");
}

void recv_raw(int from, int tag, void* data, size_t bytes) {
  auto* p = static_cast<uint8_t*>(data);
  for (size_t at = 0; at < bytes; at += kPiece) {
    const int n = int(std::min(kPiece, bytes - at));
    MPI_Status status;
    check(MPI_Recv(p + at, n, MPI_BYTE, from, tag, MPI_COMM_WORLD, &status), "MPI_Recv");
    int got = 0;
    MPI_Get_count(&status, MPI_BYTE, &got);
    if (got != n) throw Error("internal error: a message between ranks of an unexpected size");
  }
}

void Sends::send(int to, int tag, const void* data, size_t bytes) {
  const auto* p = static_cast<const uint8_t*>(data);
  for (size_t at = 0; at < bytes; at += kPiece) {
    auto* request = new MPI_Request(MPI_REQUEST_NULL);
    requests_.push_back(request);
    check(MPI_Isend(p + at, int(std::min(kPiece, bytes - at)), MPI_BYTE, to, tag, MPI_COMM_WORLD, request),
          "MPI_Isend");
  }
}

void Sends::wait() {
  for (void*& r : requests_) {
    auto* request = static_cast<MPI_Request*>(r);
    const int code = MPI_Wait(request, MPI_STATUS_IGNORE);
    delete request;
    r = nullptr;
    check(code, "MPI_Wait");
  }
  requests_.clear();
}

// Not waited for on an error (the receiver may be gone; abort_job ends the job next): the
// requests are left to MPI_Abort.
Sends::~Sends() = default;

struct Tally::Pending {
  MPI_Request request = MPI_REQUEST_NULL;
  uint64_t count = 0;
};

Tally::Tally(int tag) : tag_(tag), latest_(size_t(my_size), 0) {}

Tally::~Tally() {
  // Sent counts are 8 bytes, sent eagerly: complete, or left to MPI_Abort on an error.
  for (Pending* p : pending_) {
    int done = 0;
    MPI_Test(&p->request, &done, MPI_STATUS_IGNORE);
    if (done) delete p;
  }
}

void Tally::post(uint64_t count) {
  latest_[size_t(my_rank)] = count;
  if (my_rank == 0) return;
  // Completed sends first (their buffers freed), then this one.
  for (size_t i = 0; i < pending_.size();) {
    int done = 0;
    check(MPI_Test(&pending_[i]->request, &done, MPI_STATUS_IGNORE), "MPI_Test");
    if (done) {
      delete pending_[i];
      pending_.erase(pending_.begin() + long(i));
    } else {
      ++i;
    }
  }
  auto* p = new Pending;
  p->count = count;
  pending_.push_back(p);
  check(MPI_Isend(&p->count, 1, MPI_UINT64_T, 0, tag_, MPI_COMM_WORLD, &p->request), "MPI_Isend");
}

uint64_t Tally::poll() {
  for (;;) {
    int flag = 0;
    MPI_Status status;
    check(MPI_Iprobe(MPI_ANY_SOURCE, tag_, MPI_COMM_WORLD, &flag, &status), "MPI_Iprobe");
    if (!flag) break;
    uint64_t count = 0;
    check(MPI_Recv(&count, 1, MPI_UINT64_T, status.MPI_SOURCE, tag_, MPI_COMM_WORLD, MPI_STATUS_IGNORE), "MPI_Recv");
    // Messages from one rank arrive in order (MPI's non-overtaking rule): the last is the latest.
    latest_[size_t(status.MPI_SOURCE)] = count;
  }
  uint64_t sum = 0;
  for (uint64_t c : latest_) sum += c;
  return sum;
}

std::vector<std::vector<uint8_t>> allgather(const std::vector<uint8_t>& mine) {
  // Small messages (segment lists): sizes first, then one MPI_Allgatherv.
  const int n = int(mine.size());
  if (mine.size() > kPiece) throw Error("internal error: allgather of more than 1 GiB");
  std::vector<int> sizes(my_size), displs(my_size);
  check(MPI_Allgather(&n, 1, MPI_INT, sizes.data(), 1, MPI_INT, MPI_COMM_WORLD), "MPI_Allgather");
  size_t total = 0;
  for (int r = 0; r < my_size; ++r) displs[r] = int(total), total += size_t(sizes[r]);
  if (total > kPiece) throw Error("internal error: allgather of more than 1 GiB");
  std::vector<uint8_t> all(total);
  check(MPI_Allgatherv(mine.data(), n, MPI_BYTE, all.data(), sizes.data(), displs.data(), MPI_BYTE, MPI_COMM_WORLD),
        "MPI_Allgatherv");
  std::vector<std::vector<uint8_t>> out(my_size);
  for (int r = 0; r < my_size; ++r) out[r].assign(all.begin() + displs[r], all.begin() + displs[r] + sizes[r]);
  return out;
}

std::string broadcast(const std::string& text, int root) {
  uint64_t n = text.size();
  check(MPI_Bcast(&n, 1, MPI_UINT64_T, root, MPI_COMM_WORLD), "MPI_Bcast");
  std::string out = my_rank == root ? text : std::string(n, '\0');
  check(MPI_Bcast(out.data(), int(n), MPI_CHAR, root, MPI_COMM_WORLD), "MPI_Bcast");
  return out;
}

double max_over_ranks(double value) {
  double out = 0;
  check(MPI_Allreduce(&value, &out, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD), "MPI_Allreduce");
  return out;
}

bool all(bool ok) {
  int in = ok, out = 0;
  check(MPI_Allreduce(&in, &out, 1, MPI_INT, MPI_LAND, MPI_COMM_WORLD), "MPI_Allreduce");
  return out != 0;
}

#else
[[noreturn]] static void no_mpi() { throw Error("internal error: an MPI call in a build without MPI"); }
void barrier() {}
void send(int, int, const std::vector<uint8_t>&) { no_mpi(); }
std::vector<uint8_t> recv(int, int) { no_mpi(); }
void send_raw(int, int, const void*, size_t) { no_mpi(); }
void recv_raw(int, int, void*, size_t) { no_mpi(); }
void Sends::send(int, int, const void*, size_t) { no_mpi(); }
void Sends::wait() {}
Sends::~Sends() = default;
struct Tally::Pending {};
Tally::Tally(int tag) : tag_(tag), latest_(1, 0) {}
Tally::~Tally() = default;
void Tally::post(uint64_t count) { latest_[0] = count; }
uint64_t Tally::poll() { return latest_[0]; }
std::vector<std::vector<uint8_t>> allgather(const std::vector<uint8_t>& mine) { return {mine}; }
std::string broadcast(const std::string& text, int) { return text; }
double max_over_ranks(double value) { return value; }
bool all(bool ok) { return ok; }
#endif

}  // namespace sparsecast::mpi
