#pragma once
#include <CLI/CLI.hpp>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>


namespace sparsecast::app {

// A JSON output's text (indented by 2, newline-terminated). A file name that is not UTF-8 (Linux
// allows any bytes) is written with U+FFFD in place of the bad bytes, not a failure after the work.
std::string json_text(const nlohmann::json& j);
// Text that goes into JSON (a name, a label) must be UTF-8: throws Error naming `what` otherwise.
void require_utf8(const std::string& text, const std::string& what);

// Milliseconds since the process started (the kernel's start time in /proc/self/stat against
// CLOCK_BOOTTIME, so exec and dynamic loading count; 10 ms resolution); -1 if unknown.
double ms_since_process_start();
// The process's peak resident memory so far, MiB (getrusage).
double peak_rss_mib();

// Every command: app's own, then those registered by rooms above app (the viewer), so that
// main.cpp includes nothing above app.
void add_commands(CLI::App& app);
// A room above app registers its command with a static CommandRegistration (its library is
// linked whole, so the object is kept).
struct CommandRegistration {
  explicit CommandRegistration(void (*add)(CLI::App&));
};

void add_render_command(CLI::App& app);
void add_synth_command(CLI::App& app);
void add_bench_command(CLI::App& app);
void add_stream_command(CLI::App& app);  // cmd_stream.cpp
void add_convert_commands(CLI::App& app);  // convert, info (add_info_command) and export (add_export_command)
void add_info_command(CLI::App& app);      // cmd_info.cpp
void add_export_command(CLI::App& app);    // cmd_export.cpp
void add_sweep_command(CLI::App& app);
void add_movie_command(CLI::App& app);  // cmd_movie.cpp
void add_index_command(CLI::App& app);  // cmd_index.cpp: the in-place index of a Zarr store

}  // namespace sparsecast::app
