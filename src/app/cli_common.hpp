#pragma once
#include <CLI/CLI.hpp>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "core/vec.hpp"

namespace sparsecast::app {

// "X,Y,Z" -> finite vector; throws Error naming the option.
Vec3 parse_vec3(const std::string& text, const char* option);
// "WxH" -> image size within [1, 16384]; throws Error.
void parse_image_size(const std::string& text, unsigned& width, unsigned& height);
// "LO:HI" -> finite LO < HI; throws Error.
void parse_range(const std::string& text, double& lo, double& hi);
// A JSON output's text (indented by 2, newline-terminated). A file name that is not UTF-8 (Linux
// allows any bytes) is written with U+FFFD in place of the bad bytes, not a failure after the work.
std::string json_text(const nlohmann::json& j);
// Text that goes into JSON (a name, a label) must be UTF-8: throws Error naming `what` otherwise.
void require_utf8(const std::string& text, const std::string& what);

// The one rule for bricks that could not be read (a CRC, a codec, an I/O error), in render and
// stream alike: one warning with the count and the first error, bricks_failed in the stats, and
// exit status 0 (the frame is drawn without those bricks). Nothing is printed for 0.
void warn_failed_bricks(uint64_t failed, const std::string& first_error);

// Milliseconds since the process started (the kernel's start time in /proc/self/stat against
// CLOCK_BOOTTIME, so exec and dynamic loading count; 10 ms resolution); -1 if unknown.
double ms_since_process_start();

void add_render_command(CLI::App& app);
void add_synth_command(CLI::App& app);
void add_bench_command(CLI::App& app);
void add_stream_command(CLI::App& app);  // cmd_stream.cpp
void add_convert_commands(CLI::App& app);
void add_sweep_command(CLI::App& app);

}  // namespace sparsecast::app
