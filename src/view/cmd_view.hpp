#pragma once
#include <CLI/CLI.hpp>

namespace sparsecast::view {
// `sparsecast view`: see viewer.hpp and docs/viewer.md.
void add_view_command(CLI::App& app);
}  // namespace sparsecast::view
