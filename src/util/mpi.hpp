#pragma once
// The MPI session of a `sparsecast` started by mpirun or srun (docs/mpi.md), and the few
// collectives and messages the distributed convert and export use. Started without a launcher, MPI is never
// initialised: size() is 1 and the commands run as they always did. Built without MPI
// (SPARSECAST_MPI=OFF, or no OpenMPI found), a launch with more than one rank is refused.
// Every call below is made from the main thread only (MPI_THREAD_FUNNELED).
#include <cstdint>
#include <string>
#include <vector>

namespace sparsecast::mpi {

// Whether a launcher started this process as one of several (OMPI_COMM_WORLD_SIZE, PMI_SIZE,
// SLURM_NTASKS under srun --mpi=pmix).
bool launched();
// MPI_Init_thread when launched(); throws Error where this build has no MPI and more than one
// rank was started.
void init(int* argc, char*** argv);
void finalize();
int rank();
int size();
// The ranks of this job on this machine (MPI_Comm_split_type SHARED; 1 without MPI).
int local_size();
// The worker threads a rank takes by default (convert --threads 0 under mpirun): its share of the
// CPUs it may use (sched_getaffinity: mpirun or srun may bind it), each CPU shared equally by the
// ranks on this machine whose masks hold it (fair_share over the local ranks' masks, exchanged in
// init()). Unbound ranks: their CPUs / local_size(); ranks bound to disjoint cores: their own
// cores. Without MPI (or one rank here): the CPUs of this process's mask.
int default_threads();
// The rule of default_threads() on given CPU masks (bit i of byte i / 8: CPU i), one per local
// rank: rank `me`'s sum over its CPUs of 1 / (the ranks whose masks hold the CPU), rounded down,
// at least 1. The ranks' shares add up to at most the CPUs of all masks: no machine is
// oversubscribed by the defaults.
int fair_share(const std::vector<std::vector<uint8_t>>& masks, size_t me);
inline bool distributed() { return size() > 1; }
// Ends every rank of the job (MPI_Abort) after this one's message went to stderr.
[[noreturn]] void abort_job(int code);

void barrier();
// Bytes to one rank, any size (sent in pieces MPI's int counts can hold).
void send(int to, int tag, const std::vector<uint8_t>& bytes);
std::vector<uint8_t> recv(int from, int tag);
// `bytes` bytes from `data` / into `data`, of a size both ranks know (no length sent first): a
// buffer sent or received in place, without packing it.
void send_raw(int to, int tag, const void* data, size_t bytes);
void recv_raw(int from, int tag, void* data, size_t bytes);
// Nonblocking sends of raw buffers, which stay unchanged until wait() has returned (the
// destructor waits too, unless the job is failing).
class Sends {
 public:
  Sends() = default;
  ~Sends();
  Sends(const Sends&) = delete;
  Sends& operator=(const Sends&) = delete;
  void send(int to, int tag, const void* data, size_t bytes);
  void wait();

 private:
  std::vector<void*> requests_;  // MPI_Request, one per piece
};

// Counts posted to rank 0 as the ranks go (the progress line's global rate): post() queues this
// rank's latest count without waiting (a rank's counts only grow); rank 0's poll() takes every
// count that has arrived and returns the sum of the latest of each rank, its own included.
class Tally {
 public:
  explicit Tally(int tag);
  ~Tally();
  Tally(const Tally&) = delete;
  Tally& operator=(const Tally&) = delete;
  void post(uint64_t count);  // rank 0: its own count; others: sent to rank 0
  uint64_t poll();            // rank 0 only
  uint64_t of(int r) const { return latest_[size_t(r)]; }  // rank 0: rank r's latest

 private:
  int tag_;
  std::vector<uint64_t> latest_;
  struct Pending;
  std::vector<Pending*> pending_;
};
// Every rank's bytes, by rank.
std::vector<std::vector<uint8_t>> allgather(const std::vector<uint8_t>& mine);
std::string broadcast(const std::string& text, int root);
double max_over_ranks(double value);
// Rank 0 learns whether every rank's `ok` is true (all learn it).
bool all(bool ok);

}  // namespace sparsecast::mpi
