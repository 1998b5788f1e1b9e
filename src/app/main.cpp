// sparsecast: the command-line front end. Thin: parse, call the library, report.
#include <CLI/CLI.hpp>
#include <malloc.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <thread>
#include <exception>
#include <new>
#include <string>

#include "app/cli_common.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "util/mpi.hpp"

namespace {

// Under mpirun (docs/mpi.md) a failing rank says which it is, in one line (one write, so that
// lines of two ranks do not interleave), and ends the job (MPI_Abort: every rank stops, mpirun
// exits non-zero; the others' temporary files go with the SIGTERM that brings). Rank r waits
// r / 4 s first: an error every rank meets (a bad input) is then rank 0's one line, as its abort
// stops the others before they print. One process: the status is returned as always.
int failed(int status, const char* kind, const char* what) {
  const bool ranks = sparsecast::mpi::distributed();
  std::string line = "sparsecast: ";
  if (ranks)
    line += "rank " + std::to_string(sparsecast::mpi::rank()) + " of " + std::to_string(sparsecast::mpi::size()) + ": ";
  line += std::string(kind) + ": " + what + (status == 2 ? " (see --help)\n" : "\n");
  if (!ranks) {
    std::fputs(line.c_str(), stderr);
    return status;
  }
  // Staggered (0.25 s per rank, at most 2 s): of several ranks failing at once, the lowest
  // prints and its abort stops the others first.
  std::this_thread::sleep_for(std::chrono::milliseconds(250 * std::min(sparsecast::mpi::rank(), 8)));
  std::fflush(stderr);
  if (::write(STDERR_FILENO, line.data(), line.size()) < 0) {
  }  // nothing more to say where stderr is gone
  sparsecast::mpi::abort_job(status);
}

int run(int argc, char** argv) {
  CLI::App app{"sparsecast: out-of-core sparse volume renderer (Vulkan, Chebyshev empty-space skipping)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "sparsecast 0.1.0");
  sparsecast::app::add_commands(app);
  try {
    // Under mpirun only convert and export share the work; any other command would run N times.
    if (sparsecast::mpi::distributed() && argc > 1 && std::string(argv[1]) != "convert" &&
        std::string(argv[1]) != "export")
      throw sparsecast::Error("under mpirun only convert and export run (on every rank, each doing its share); run '" +
                              std::string(argv[1]) + "' without mpirun");
    app.parse(argc, argv);
    return 0;
  } catch (const CLI::CallForHelp&) {
    std::printf("%s", app.help().c_str());
    return 0;
  } catch (const CLI::CallForAllHelp&) {
    std::printf("%s", app.help("", CLI::AppFormatMode::All).c_str());
    return 0;
  } catch (const CLI::CallForVersion& e) {
    std::printf("%s\n", e.what());
    return 0;
  } catch (const CLI::ParseError& e) {
    return failed(2, "error", e.what());
  } catch (const sparsecast::Error& e) {
    return failed(1, "error", e.what());
  } catch (const std::bad_alloc&) {
    return failed(1, "error", "out of host memory");
  } catch (const std::exception& e) {
    return failed(1, "internal error", e.what());
  }
}

}  // namespace

int main(int argc, char** argv) {
  // glibc gives each new thread its own malloc arena, up to 8 per core: memory one thread freed
  // stays resident in its arena while others allocate afresh. A URL rendered with no index built
  // its index on TBB workers, reader and transport threads, then streamed on others: 380-390 MiB
  // peak RSS at a 128 MiB budget, 353-359 MiB with one arena per hardware thread (345-357 with
  // ensure_zarr_index's malloc_trim too; same wall time; docs/benchmarks.md, issue 29). Set before
  // any thread starts.
  mallopt(M_ARENA_MAX, int(std::max(2u, std::thread::hardware_concurrency())));
  // SIGINT, SIGTERM, SIGHUP: temporary outputs removed, exit status 128 + signal.
  sparsecast::install_signal_cleanup();
  try {
    sparsecast::mpi::init(&argc, &argv);  // only when started by mpirun or srun
  } catch (const sparsecast::Error& e) {
    std::fprintf(stderr, "sparsecast: error: %s\n", e.what());
    return 1;
  }
  const int status = run(argc, argv);
  sparsecast::mpi::finalize();
  return status;
}
