// sparsecast: the command-line front end. Thin: parse, call the library, report.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <new>
#include <string>

#include "app/cli_common.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"
#include "util/mpi.hpp"

namespace {

// Under mpirun (docs/mpi.md) a failing rank says which it is, in one line, and ends the job
// (MPI_Abort: every rank stops, mpirun exits non-zero; the others' temporary files go with the
// SIGTERM that brings). One process: the status is returned as always.
int failed(int status, const char* format, const char* what) {
  if (sparsecast::mpi::distributed()) {
    std::fprintf(stderr, "sparsecast: rank %d of %d: ", sparsecast::mpi::rank(), sparsecast::mpi::size());
    std::fprintf(stderr, format, what);
    sparsecast::mpi::abort_job(status);
  }
  std::fprintf(stderr, "sparsecast: ");
  std::fprintf(stderr, format, what);
  return status;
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
    return failed(2, "error: %s (see --help)\n", e.what());
  } catch (const sparsecast::Error& e) {
    return failed(1, "error: %s\n", e.what());
  } catch (const std::bad_alloc&) {
    return failed(1, "error: %s\n", "out of host memory");
  } catch (const std::exception& e) {
    return failed(1, "internal error: %s\n", e.what());
  }
}

}  // namespace

int main(int argc, char** argv) {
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
