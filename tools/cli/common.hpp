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
  std::string run_dir;      // --run-dir: the run's record (tools/cli/config.hpp); empty = none
  std::string config_file;  // --config: the file options were read from; empty = none
  // Starts the run record (config.json, log.txt) in `dir` when --run-dir was not given: for commands whose
  // output IS a directory (demo), called once they have checked that they may write there. Set by main.
  std::function<void(const std::string& dir)> record_run;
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

// `mneu bench NAME`: each benchmark registers itself (cmd_bench*.cpp); `sub` is the benchmark's own
// subcommand.
struct BenchCommand {
  const char* name;
  const char* help;
  std::function<Runner(CLI::App& sub, Globals& g)> setup;
};
std::vector<BenchCommand>& bench_registry();
struct RegisterBench {
  RegisterBench(const char* name, const char* help, std::function<Runner(CLI::App&, Globals&)> setup) {
    bench_registry().push_back({name, help, std::move(setup)});
  }
};

}  // namespace mneu::cli
