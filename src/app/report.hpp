#pragma once
// What the commands report: statistics helpers shared by render, bench, stream and sweep.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "app/convert_jobs.hpp"

namespace sparsecast::app {

// Peak and current RSS and its parts, from /proc/self/status (empty where there is none).
nlohmann::json host_memory_json();

double median(std::vector<double> v);

// convert --stats: one line per rank (one for a convert in one process: the whole input read,
// every non-empty brick written, in `seconds`).
void print_rank_figures(const ConvertResult& result, double seconds);

// Writes `text` (a JSON document) to path through a temporary file and a rename.
void write_text_file(const std::string& path, const std::string& text);

}  // namespace sparsecast::app
