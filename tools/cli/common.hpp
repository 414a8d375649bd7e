#pragma once
// tools/cli/common.hpp: what every subcommand shares: global options and the command registry.
#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace mneu::cli {

struct Globals {
  int threads = 0;          // 0 = all cores
  std::uint64_t seed = 0;
  bool quiet = false;
};

// A subcommand registers its options on `sub` and returns the function that runs it (exit status).
using Runner = std::function<int()>;
struct Command {
  const char* name;
  const char* help;
  std::function<Runner(CLI::App& sub, Globals& g)> setup;
};

std::vector<Command>& registry();
struct Register {
  Register(const char* name, const char* help, std::function<Runner(CLI::App&, Globals&)> setup) {
    registry().push_back({name, help, std::move(setup)});
  }
};

}  // namespace mneu::cli
