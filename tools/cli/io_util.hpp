#pragma once
// tools/cli/io_util.hpp: output-path rules shared by the subcommands: never write over an input, and
// never over an existing output unless --force.
#include <filesystem>
#include <string>
#include <vector>

#include "core/error.hpp"

namespace mneu::cli {

inline void check_output(const std::string& out, const std::vector<std::string>& inputs, bool force) {
  namespace fs = std::filesystem;
  std::error_code ec;
  for (const auto& in : inputs)
    if (!in.empty() && fs::exists(in, ec) && fs::exists(out, ec) && fs::equivalent(in, out, ec))
      throw Error(out, "", "is also an input; mneu never overwrites its inputs");
  if (!force && fs::exists(out, ec)) throw Error(out, "", "exists; pass --force to overwrite it");
}

}  // namespace mneu::cli
