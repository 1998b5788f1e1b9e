#pragma once
#include <CLI/CLI.hpp>
#include <string>

#include "scene/scene_desc.hpp"

namespace sparsecast {

// The scene options of `render`, `bench`, `stream` and `view`: each option's text is parsed once,
// when CLI11 reads it, into the typed field of `cli` (option_syntax.hpp).
struct SceneArgs {
  SceneDesc cli;           // what the command line gave
  std::string scene_file;  // --scene
  // The description a command renders: merge(command line, merge(scene file, `defaults`)),
  // validated (scene_desc.hpp has the rule).
  SceneDesc desc(const SceneDesc& defaults = {}) const;
};
// `defaults_help`: the command's own image size default, for the help text.
void add_scene_options(CLI::App& cmd, SceneArgs& args, const char* size_default = "512x512");

}  // namespace sparsecast
