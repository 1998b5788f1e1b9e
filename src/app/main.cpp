// sparsecast: the command-line front end. Thin: parse, call the library, report.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <exception>
#include <new>

#include "app/cli_common.hpp"
#include "util/atomic_file.hpp"
#include "util/error.hpp"

int main(int argc, char** argv) {
  // SIGINT, SIGTERM, SIGHUP: temporary outputs removed, exit status 128 + signal.
  sparsecast::install_signal_cleanup();
  CLI::App app{"sparsecast: out-of-core sparse volume renderer (Vulkan, Chebyshev empty-space skipping)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "sparsecast 0.1.0");
  sparsecast::app::add_commands(app);
  try {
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
    std::fprintf(stderr, "sparsecast: error: %s (see --help)\n", e.what());
    return 2;
  } catch (const sparsecast::Error& e) {
    std::fprintf(stderr, "sparsecast: error: %s\n", e.what());
    return 1;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "sparsecast: error: out of host memory\n");
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sparsecast: internal error: %s\n", e.what());
    return 1;
  }
}
