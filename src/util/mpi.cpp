// util/mpi.hpp: OpenMPI where the build found it (SPARSECAST_HAVE_MPI), otherwise one rank.
#include "util/mpi.hpp"

#include <cstdio>
#include <cstdlib>
#include <cstring>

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
int my_rank = 0, my_size = 1, my_local_size = 1;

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
