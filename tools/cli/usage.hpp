#pragma once
// tools/cli/usage.hpp: the command line's help and its mistakes, in mneu's voice.
//
// - Subcommands are listed by workflow (command_group, command_rank): the method's steps in the order a
//   user takes them, then inspection, then batches and benchmarks.
// - `mneu help` = `mneu --help`; `mneu help CMD [SUB]` = `mneu CMD [SUB] --help`; `mneu help options
//   [--json]` lists every option name of every command (the naming table of the README is checked
//   against it).
// - A mistyped command or option is named with the nearest one ("unknown command 'trian'; did you mean
//   'train'?"); CLI11's messages are rewritten to name the command and what it expected. Exit 2.
#include <CLI/CLI.hpp>
#include <optional>
#include <string>
#include <vector>

namespace mneu::cli {

// Help heading and position of a subcommand in the listing.
std::string command_group(const std::string& name);
int command_rank(const std::string& name);

// Handles `mneu help ...` (help text, exit status) and an unknown first command (message, 2); rewrites
// nothing else. std::nullopt: parse as usual.
std::optional<int> help_or_unknown_command(CLI::App& app, std::vector<std::string>& args);

// "mneu: usage error: ..." for a CLI11 parse error (after a failed parse of `app`).
std::string usage_message(CLI::App& app, const CLI::ParseError& e);

// Every option of every command: {"commands": {"edit": [{"name", "names", "old_names", "help", "group",
// "type", "default", "required"}...]}}.
std::string options_listing(CLI::App& app, bool json);

}  // namespace mneu::cli
