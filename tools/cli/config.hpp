#pragma once
// tools/cli/config.hpp: configuration files and run records, for every subcommand.
//
// Config file (`mneu --config FILE <command> ...`, global): a JSON object (or, for a .toml file, flat
// TOML `key = value` lines) whose keys are the long option names of the chosen subcommand, without the
// dashes ({"iters": 200, "mode": "both"}; "color_iters" is accepted for "color-iters"), or its
// positional names ("model"), or a global option ("threads", "seed", "quiet"). Values: string, number,
// bool (flags take only bools), or an array for options that take several values. Options given on the
// command line win over the file. An unknown key, a value of the wrong kind or a malformed file is
// Error(file, "key 'k'" or "line L", what was expected) -> exit 1. A resolved config.json written by
// --run-dir ({"command": [...], "options": {...}}) is itself a valid config file: its "options" are read
// (and "command" must name the same subcommand).
//
// Run records (`mneu --run-dir DIR <command> ...`, global): DIR is created, and
//   DIR/config.json  every option of the command and the globals, with its value after config file and
//                    defaults ({"command": ["edit"], "argv": [...], "options": {...}});
//   DIR/log.txt      everything the run printed (stdout and stderr; terminal progress lines are kept
//                    only in their final form);
//   outputs          relative paths given to the output options (-o/--output, --metrics, --trace) are
//                    taken relative to DIR; absolute paths are kept.
// `mneu batch` runs every job with --run-dir DIR/<id>.
#include <CLI/CLI.hpp>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace mneu::cli {

// The CLI11 config formatter behind --config. `root` is the main app (its parsed subcommands say which
// command the keys belong to); reading throws mneu::Error.
class JsonConfig : public CLI::Config {
 public:
  explicit JsonConfig(CLI::App* root) : root_(root) {}
  std::string to_config(const CLI::App* app, bool default_also, bool write_description,
                        std::string prefix) const override;
  std::vector<CLI::ConfigItem> from_config(std::istream& input) const override;

 private:
  CLI::App* root_;
};

// The items of a parsed config object for the command chosen in `root` (exposed for tests).
std::vector<CLI::ConfigItem> config_items(const nlohmann::json& j, CLI::App& root, const std::string& file);

// The deepest parsed subcommand ("bench mlp" -> mlp), or root when none is parsed.
CLI::App* chosen_command(CLI::App& root);

// {"command": [...], "argv": [...], "options": {name: value}}: every option (positionals by name, long
// options without dashes) of the chosen command and of root, after config file and defaults.
nlohmann::json resolved_config(CLI::App& root, const std::vector<std::string>& argv);

// The output options that --run-dir redirects (long names).
inline const std::vector<std::string>& run_dir_output_options() {
  static const std::vector<std::string> names{"output", "metrics", "trace"};
  return names;
}
// Makes relative values of the output options of `cmd` relative to dir (rewrites the bound variables).
void redirect_outputs(CLI::App& cmd, const std::string& dir);

// Copies what the process writes to stdout and stderr into a log file as well, until destroyed (or
// finish()). Not copyable; one at a time.
class LogTee {
 public:
  explicit LogTee(const std::string& path);
  ~LogTee();
  void finish();
  LogTee(const LogTee&) = delete;
  LogTee& operator=(const LogTee&) = delete;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mneu::cli
