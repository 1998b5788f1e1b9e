#pragma once
// The MPI session of a `sparsecast` started by mpirun or srun (docs/mpi.md), and the few
// collectives the distributed convert and export use. Started without a launcher, MPI is never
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
inline bool distributed() { return size() > 1; }
// Ends every rank of the job (MPI_Abort) after this one's message went to stderr.
[[noreturn]] void abort_job(int code);

void barrier();
// Bytes to one rank, any size (sent in pieces MPI's int counts can hold).
void send(int to, int tag, const std::vector<uint8_t>& bytes);
std::vector<uint8_t> recv(int from, int tag);
// Every rank's bytes, by rank.
std::vector<std::vector<uint8_t>> allgather(const std::vector<uint8_t>& mine);
std::string broadcast(const std::string& text, int root);
double max_over_ranks(double value);
// Rank 0 learns whether every rank's `ok` is true (all learn it).
bool all(bool ok);

// A file every rank writes parts of (MPI-IO: MPI_File_open on MPI_COMM_WORLD, independent
// write_at), opened on an existing file by all ranks at once.
class SharedFile {
 public:
  explicit SharedFile(const std::string& path);  // collective
  ~SharedFile();
  SharedFile(const SharedFile&) = delete;
  SharedFile& operator=(const SharedFile&) = delete;
  void write_at(uint64_t offset, const void* data, size_t bytes);  // throws Error (ENOSPC: says so)
  void close();  // collective; throws Error

 private:
  std::string path_;
  void* file_ = nullptr;  // MPI_File
};

}  // namespace sparsecast::mpi
