// mneu: the command-line tool. Exit status: 0 success, 1 bad input or failure (one clear message),
// 2 bad usage.
#include <malloc.h>
#include <unistd.h>

#include <algorithm>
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
#include "io_util.hpp"
#include "options.hpp"
#include "progress.hpp"
#include "usage.hpp"
#include "version.hpp"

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

namespace {

using namespace mneu::cli;

// The global options and the subcommands, grouped by workflow in --help.
void build_app(CLI::App& app, Globals& g, bool& check_numerics, std::map<CLI::App*, Runner>& runners) {
  app.formatter(std::make_shared<HelpFormatter>());
  const std::string demo = demo_model_path();
  app.set_version_flag("--version", version_text() + "\ndemo model: " + (demo.empty() ? "not found" : demo));
  app.require_subcommand(1);
  app.option_defaults()->always_capture_default();  // --help and config.json show every default
  app.set_config("--config", "", "read options from this JSON (or flat .toml) file: keys are the command's long options "
                 "({\"iters\": 200}); the command line overrides it")->check(CLI::ExistingFile);
  app.config_formatter(std::make_shared<JsonConfig>(&app));
  app.allow_config_extras(CLI::config_extras_mode::error);
  opt(app, "--run-dir", g.run_dir, "record the run in this folder: config.json (resolved options), log.txt, "
      "and relative -o/--metrics/--trace paths land here");
  opt(app, "--threads", g.threads, "worker threads (0 = all cores)").min(0);
  opt(app, "--seed", g.seed, "random seed");
  flag(app, "--quiet,-q", g.quiet, "print only errors and final results");
  flag(app, "--check-numerics", check_numerics, "stop at the first op whose output is NaN or Inf and name it");
  app.footer("mneu help CMD (or mneu CMD --help) shows a command's options and examples; mneu help options lists every "
             "option name.\nExit status: 0 success, 1 bad input or failure, 2 bad usage.");
  std::vector<Command> cmds = registry();
  std::stable_sort(cmds.begin(), cmds.end(),
                   [](const Command& a, const Command& b) { return command_rank(a.name) < command_rank(b.name); });
  for (auto& c : cmds) {
    CLI::App* sub = app.add_subcommand(c.name, c.help);
    sub->group(command_group(c.name));
    sub->fallthrough();  // global options may follow the subcommand
    runners[sub] = c.setup(*sub, g);
  }
}

}  // namespace

int main(int argc, char** argv) {
  // The CLI's batches allocate and free many 0.1-10 MB temporaries; glibc would mmap and unmap each one
  // and page-fault it back in (a quarter of a training step's time). Keep such blocks in the heap. This
  // is process-wide, so it is the program's choice (here), not the library's.
  mallopt(M_MMAP_THRESHOLD, 512 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  CLI::App app{"mneu: edit NeuS neural implicit fields through coloured meshes, on the CPU", "mneu"};
  Globals g;
  bool check_numerics = false;  // reliability: stop at the first op producing NaN/Inf (autodiff/numerics.hpp)
  std::map<CLI::App*, Runner> runners;
  build_app(app, g, check_numerics, runners);
  std::vector<std::string> args(argv + 1, argv + argc);
  // `mneu help [CMD...]`, `mneu help options [--json]`, and a mistyped command, before CLI11 sees them.
  if (const auto handled = help_or_unknown_command(app, args)) return *handled;
  try {
    std::vector<std::string> rev(args.rbegin(), args.rend());
    app.parse(rev);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "%s\n", usage_message(app, e).c_str());
    return 2;
  } catch (const mneu::UsageError& e) {  // a bad value in a --config file
    std::fprintf(stderr, "mneu: usage error: %s\n", e.what());
    return 2;
  } catch (const mneu::Error& e) {  // a bad --config file (tools/cli/config.cpp)
    std::fprintf(stderr, "mneu: error: %s\n", e.what());
    return 1;
  }
  if (!g.quiet)
    for (const auto& n : old_spelling_notes(*chosen_command(app), args)) std::fprintf(stderr, "mneu: note: %s\n", n.c_str());
  if (auto* c = app.get_config_ptr(); c && c->count() > 0) g.config_file = c->results().front();
  std::unique_ptr<LogTee> tee;
  int rc = 2;
  std::vector<std::string> full_args{argv[0]};
  full_args.insert(full_args.end(), args.begin(), args.end());
  // The run record (tools/cli/config.hpp): resolved options, then the log.
  auto start_record = [&](const std::string& dir) {
    if (tee) return;
    mneu::write_file_atomic((std::filesystem::path(dir) / "config.json").string(),
                            resolved_config(app, full_args).dump(2) + "\n");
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
