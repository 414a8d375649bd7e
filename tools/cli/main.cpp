// mneu: the command-line tool. Exit status: 0 success, 1 bad input or failure (one clear message),
// 2 bad usage.
#include <malloc.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>

#include <mneu/autodiff/numerics.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/core/atomic_file.hpp>
#include "common.hpp"
#include "config.hpp"
#include "progress.hpp"

namespace mneu::cli {
std::vector<Command>& registry() {
  static std::vector<Command> r;
  return r;
}
std::vector<BenchCommand>& bench_registry() {
  static std::vector<BenchCommand> r;
  return r;
}
}  // namespace mneu::cli

int main(int argc, char** argv) {
  using namespace mneu::cli;
  // The CLI's batches allocate and free many 0.1-10 MB temporaries; glibc would mmap and unmap each one
  // and page-fault it back in (a quarter of a training step's time). Keep such blocks in the heap. This
  // is process-wide, so it is the program's choice (here), not the library's.
  mallopt(M_MMAP_THRESHOLD, 512 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  CLI::App app{"mneu: edit NeuS neural implicit fields through coloured meshes, on the CPU"};
  app.set_version_flag("--version", "mneu 0.1.0");
  app.require_subcommand(1);
  app.option_defaults()->always_capture_default();  // --help and config.json show every default
  Globals g;
  app.set_config("--config", "", "read options from this JSON (or flat .toml) file: keys are the command's long options "
                 "({\"iters\": 200}); the command line overrides it")->check(CLI::ExistingFile);
  app.config_formatter(std::make_shared<JsonConfig>(&app));
  app.allow_config_extras(CLI::config_extras_mode::error);
  app.add_option("--run-dir", g.run_dir, "record the run in this directory: config.json (resolved options), log.txt, "
                 "and relative -o/--metrics/--trace paths land here");
  app.add_option("--threads", g.threads, "worker threads (0 = all cores)")->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--seed", g.seed, "random seed")->capture_default_str();
  app.add_flag("--quiet,-q", g.quiet, "print only errors and final results");
  bool check_numerics = false;  // reliability: stop at the first op producing NaN/Inf (autodiff/numerics.hpp)
  app.add_flag("--check-numerics", check_numerics, "stop at the first op whose output is NaN or Inf and name it");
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
  } catch (const mneu::Error& e) {  // a bad --config file (tools/cli/config.cpp)
    std::fprintf(stderr, "mneu: error: %s\n", e.what());
    return 1;
  }
  if (auto* c = app.get_config_ptr(); c && c->count() > 0) g.config_file = c->results().front();
  std::unique_ptr<LogTee> tee;
  int rc = 2;
  const std::vector<std::string> args(argv, argv + argc);
  // The run record (tools/cli/config.hpp): resolved options, then the log.
  auto start_record = [&](const std::string& dir) {
    if (tee) return;
    mneu::write_file_atomic((std::filesystem::path(dir) / "config.json").string(), resolved_config(app, args).dump(2) + "\n");
    stderr_tty_state() = isatty(fileno(stderr)) ? 1 : 0;
    tee = std::make_unique<LogTee>((std::filesystem::path(dir) / "log.txt").string());
  };
  g.record_run = start_record;
  try {
    if (!g.run_dir.empty()) {
      std::error_code ec;
      std::filesystem::create_directories(g.run_dir, ec);
      if (!std::filesystem::is_directory(g.run_dir))
        throw mneu::Error(g.run_dir, "", "cannot create the run directory" + (ec ? ": " + ec.message() : std::string()));
      redirect_outputs(*chosen_command(app), g.run_dir);
      start_record(g.run_dir);
    }
    mneu::ThreadScope scope(g.threads);
    // --check-numerics: one check for the whole command, installed on this thread (and so in every task
    // it starts).
    mneu::ad::NumericsCheck numerics;
    mneu::ad::NumericsScope numerics_scope(check_numerics ? &numerics : nullptr);
    for (auto& [sub, run] : runners)
      if (sub->parsed()) {
        rc = run();
        break;
      }
  } catch (const mneu::UsageError& e) {
    std::fprintf(stderr, "mneu: usage error: %s\n", e.what());
    rc = 2;
  } catch (const mneu::Error& e) {
    std::fprintf(stderr, "mneu: error: %s\n", e.what());
    rc = 1;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "mneu: error: out of memory\n");
    rc = 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mneu: error: %s\n", e.what());
    rc = 1;
  }
  if (tee) tee->finish();
  return rc;
}
