// mneu: the command-line tool. Exit status: 0 success, 1 bad input or failure (one clear message),
// 2 bad usage.
#include <cstdio>
#include <iostream>
#include <map>

#include "core/error.hpp"
#include "core/parallel.hpp"
#include "tools/cli/common.hpp"

namespace mneu::cli {
std::vector<Command>& registry() {
  static std::vector<Command> r;
  return r;
}
}  // namespace mneu::cli

int main(int argc, char** argv) {
  using namespace mneu::cli;
  CLI::App app{"mneu: edit NeuS neural implicit fields through coloured meshes, on the CPU"};
  app.set_version_flag("--version", "mneu 0.1.0");
  app.require_subcommand(1);
  Globals g;
  app.add_option("--threads", g.threads, "worker threads (0 = all cores)")->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--seed", g.seed, "random seed")->capture_default_str();
  app.add_flag("--quiet,-q", g.quiet, "print only errors and final results");
  std::map<CLI::App*, Runner> runners;
  for (auto& c : registry()) {
    CLI::App* sub = app.add_subcommand(c.name, c.help);
    sub->fallthrough();  // global options may follow the subcommand
    runners[sub] = c.setup(*sub, g);
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return 2;
  }
  try {
    mneu::ThreadScope scope(g.threads);
    for (auto& [sub, run] : runners)
      if (sub->parsed()) return run();
    return 2;
  } catch (const mneu::UsageError& e) {
    std::fprintf(stderr, "mneu: usage error: %s\n", e.what());
    return 2;
  } catch (const mneu::Error& e) {
    std::fprintf(stderr, "mneu: error: %s\n", e.what());
    return 1;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "mneu: error: out of memory\n");
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mneu: error: %s\n", e.what());
    return 1;
  }
}
