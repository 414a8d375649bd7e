#pragma once
// tools/cli/io_util.hpp: what the subcommands share about files: never write over an input, never over
// a directory, never over an existing output unless --force; and loading a model argument.
#include <CLI/CLI.hpp>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <mneu/core/error.hpp>
#include <mneu/field/model.hpp>

namespace mneu::cli {

inline void check_output(const std::string& out, const std::vector<std::string>& inputs, bool force) {
  namespace fs = std::filesystem;
  std::error_code ec;
  for (const auto& in : inputs)
    if (!in.empty() && fs::exists(in, ec) && fs::exists(out, ec) && fs::equivalent(in, out, ec))
      throw Error(out, "", "is also an input; mneu never overwrites its inputs");
  if (fs::is_directory(out, ec)) throw Error(out, "", "is a directory, expected a file name");
  if (!force && fs::exists(out, ec)) throw Error(out, "", "exists; pass --force to overwrite it");
}

// Loads either kind of model file (cmd_model.cpp); `scale` only matters for, and must agree with, the
// file's SDF scale.
NeusModel load_model_arg(const std::string& path, std::optional<float> scale);
// The --scale option of commands that take a model (cmd_model.cpp).
void add_scale_option(CLI::App& sub, std::optional<float>& scale);

}  // namespace mneu::cli
