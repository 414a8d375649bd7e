#include "usage.hpp"

#include <algorithm>
#include <cstdio>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "config.hpp"
#include "options.hpp"

namespace mneu::cli {

namespace {

struct GroupSpec {
  const char* heading;
  std::vector<std::string> commands;
};

// The listing of `mneu --help`: the method's steps in the order a user takes them, then inspection,
// then batches and benchmarks. A command missing here is listed last.
const std::vector<GroupSpec>& groups() {
  static const std::vector<GroupSpec> g = {
      {"Workflow (in the order of the method)", {"demo", "train", "import", "info", "extract", "edit", "render", "motion", "view"}},
      {"Inspection", {"grad", "query", "gradcheck"}},
      {"Batches and benchmarks", {"batch", "bench"}},
  };
  return g;
}

// The option of `app` (or of its parents: options fall through) that `token` names.
const CLI::Option* find_option(const CLI::App* app, const std::string& token) {
  const std::string name = token.substr(0, token.find('='));
  for (const CLI::App* a = app; a; a = a->get_parent())
    for (const CLI::Option* o : a->get_options())
      if (!o->get_positional() || o->nonpositional())
        if (o->check_name(name)) return o;
  return nullptr;
}

std::vector<std::string> option_names(const CLI::App* app) {
  std::vector<std::string> names;
  for (const CLI::App* a = app; a; a = a->get_parent())
    for (const CLI::Option* o : a->get_options()) {
      for (const auto& l : o->get_lnames()) names.push_back("--" + l);
      for (const auto& s : o->get_snames()) names.push_back("-" + s);
    }
  return names;
}

std::vector<std::string> subcommand_names(const CLI::App* app) {
  std::vector<std::string> names;
  for (const CLI::App* s : app->get_subcommands([](const CLI::App*) { return true; })) names.push_back(s->get_name());
  return names;
}

CLI::App* find_subcommand(CLI::App* app, const std::string& name) {
  for (CLI::App* s : app->get_subcommands([](CLI::App*) { return true; }))
    if (s->get_name() == name) return s;
  return nullptr;
}

std::string help_hint(const CLI::App* cmd) {
  const std::string path = command_path_of(cmd);
  return path.empty() ? "mneu --help lists the commands" : "mneu help " + path + " lists its options and examples";
}

std::string unknown_command(const CLI::App* parent, const std::string& word) {
  const std::string path = command_path_of(parent);
  const std::string near = nearest(word, subcommand_names(parent));
  return "mneu: usage error: unknown command '" + (path.empty() ? "" : path + " ") + word + "'" +
         (near.empty() ? "" : "; did you mean '" + (path.empty() ? "" : path + " ") + near + "'?") + "\n  commands: " +
         join(subcommand_names(parent), ", ") + " (" + help_hint(parent) + ")";
}

// The first word of args that is not a global option or its value; npos if none.
std::size_t first_word(const CLI::App& app, const std::vector<std::string>& args) {
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a.empty() || a[0] != '-' || a == "-" ) return i;
    const CLI::Option* o = find_option(&app, a);
    if (!o) return std::string::npos;  // an unknown option: CLI11's parse reports it
    if (o->get_expected_min() != 0 && a.find('=') == std::string::npos) ++i;  // skip its value (not a flag)
  }
  return std::string::npos;
}

std::string print_help(const CLI::App* a, const std::string& prev) {
  return a->help(prev);
}

// The tokens CLI11 lists in "The following arguments were not expected: b a" (argument order restored).
std::vector<std::string> unexpected_tokens(const std::string& what) {
  const auto p = what.find(": ");
  std::vector<std::string> t;
  if (p == std::string::npos) return t;
  std::stringstream ss(what.substr(p + 2));
  std::string w;
  while (ss >> w) t.push_back(w);
  std::reverse(t.begin(), t.end());
  return t;
}

std::string extras_message(const CLI::App* cmd, const std::string& what) {
  const std::string path = command_path_of(cmd);
  const std::string who = path.empty() ? "mneu" : "`mneu " + path + "`";
  const std::vector<std::string> toks = unexpected_tokens(what);
  for (const auto& t : toks)
    if (t.size() > 1 && t[0] == '-' && !find_option(cmd, t)) {
      const std::string name = t.substr(0, t.find('='));
      const std::string near = nearest(name, option_names(cmd));
      return who + " has no option " + name + (near.empty() ? "" : "; did you mean " + near + "?");
    }
  for (const auto& t : toks)
    if (t.empty() || t[0] != '-') {
      if (!cmd->get_subcommands([](const CLI::App*) { return true; }).empty()) return "";  // an unknown subcommand
      std::vector<std::string> pos;
      for (const CLI::Option* o : cmd->get_options())
        if (o->get_positional() && !o->nonpositional()) pos.push_back(o->get_name(true, false));
      return who + ": unexpected argument '" + t + "' (" +
             (pos.empty() ? "it takes no positional argument" : "its positional argument: " + join(pos, ", ")) +
             "; options start with --)";
    }
  return what;
}

std::string required_message(const CLI::App* cmd, const std::string& what) {
  const std::string path = command_path_of(cmd);
  if (what.find("subcommand") != std::string::npos)
    return "give a command" + std::string(path.empty() ? "" : " of `mneu " + path + "`") + ": " +
           join(subcommand_names(cmd), ", ");
  for (const CLI::Option* o : cmd->get_options())
    if (o->get_required() && o->count() == 0) {
      const std::string name = o->get_positional() && !o->nonpositional() ? o->get_name(true, false)
                                                                          : o->get_name(false, true);
      return "`mneu " + path + "` needs " + name + ": " + o->get_description();
    }
  return what;
}

std::string validation_message(const std::string& what) {
  // Validators of tools/cli/options.hpp say "must be ..."; CLI11 prefixes "NAME: ".
  const auto p = what.find(": ");
  if (p != std::string::npos && what.compare(p + 2, 5, "must ") == 0) return what.substr(0, p) + " " + what.substr(p + 2);
  return what;
}

}  // namespace

std::string command_group(const std::string& name) {
  for (const auto& g : groups())
    if (std::find(g.commands.begin(), g.commands.end(), name) != g.commands.end()) return g.heading;
  return "Other commands";
}

int command_rank(const std::string& name) {
  int r = 0;
  for (const auto& g : groups())
    for (const auto& c : g.commands) {
      if (c == name) return r;
      ++r;
    }
  return r;
}

std::optional<int> help_or_unknown_command(CLI::App& app, std::vector<std::string>& args) {
  // A negative axis after an option ("--orbit-up -y") is its value, not a short option.
  for (std::size_t k = 0; k + 1 < args.size(); ++k)
    if (args[k].rfind("--", 0) == 0 && args[k].find('=') == std::string::npos && args[k + 1].size() == 2 &&
        args[k + 1][0] == '-' && (args[k + 1][1] == 'x' || args[k + 1][1] == 'y' || args[k + 1][1] == 'z')) {
      args[k] += "=" + args[k + 1];
      args.erase(args.begin() + std::ptrdiff_t(k) + 1);
    }
  const std::size_t i = first_word(app, args);
  if (i == std::string::npos) return std::nullopt;
  if (args[i] == "help") {
    const std::vector<std::string> rest(args.begin() + std::ptrdiff_t(i) + 1, args.end());
    if (rest.empty()) {
      std::printf("%s", print_help(&app, "").c_str());
      return 0;
    }
    if (rest[0] == "options") {
      const bool json = std::find(rest.begin(), rest.end(), "--json") != rest.end();
      std::printf("%s", options_listing(app, json).c_str());
      return 0;
    }
    CLI::App* a = &app;
    std::string prev = app.get_name();
    for (const auto& w : rest) {
      if (!w.empty() && w[0] == '-') break;
      CLI::App* s = find_subcommand(a, w);
      if (!s) {
        std::fprintf(stderr, "%s\n", unknown_command(a, w).c_str());
        return 2;
      }
      if (a != &app) prev += " " + a->get_name();
      a = s;
    }
    std::printf("%s", print_help(a, prev).c_str());
    return 0;
  }
  if (args[i].empty() || args[i][0] == '-' || find_subcommand(&app, args[i])) return std::nullopt;
  std::fprintf(stderr, "%s\n", unknown_command(&app, args[i]).c_str());
  return 2;
}

std::string usage_message(CLI::App& app, const CLI::ParseError& e) {
  CLI::App* cmd = chosen_command(app);
  std::string msg;
  if (dynamic_cast<const CLI::ExtrasError*>(&e)) {
    msg = extras_message(cmd, e.what());
    if (msg.empty()) {  // an unknown subcommand of a command with subcommands (bench)
      for (const auto& t : unexpected_tokens(e.what()))
        if (!t.empty() && t[0] != '-') return unknown_command(cmd, t);
    }
  } else if (dynamic_cast<const CLI::RequiredError*>(&e)) {
    for (const CLI::App* a = cmd; a; a = a->get_parent())  // "bench mpl": a word that is no subcommand
      for (const auto& w : a->remaining())
        if (!w.empty() && w[0] != '-' && !cmd->get_subcommands([](const CLI::App*) { return true; }).empty())
          return unknown_command(cmd, w);
    msg = required_message(cmd, e.what());
  } else if (dynamic_cast<const CLI::ValidationError*>(&e)) {
    msg = validation_message(e.what());
  } else if (dynamic_cast<const CLI::ArgumentMismatch*>(&e)) {
    msg = std::string(e.what()) + " (each option takes its value once; lists are comma separated: 7,8,9)";
  } else {
    msg = e.what();
  }
  return "mneu: usage error: " + msg + "\n  (" + help_hint(cmd) + ")";
}

std::string options_listing(CLI::App& app, bool json) {
  nlohmann::json cmds = nlohmann::json::object();
  std::map<std::string, std::vector<std::string>> users;  // option name -> commands
  std::vector<const CLI::App*> todo{&app};
  while (!todo.empty()) {
    const CLI::App* a = todo.front();
    todo.erase(todo.begin());
    for (const CLI::App* s : a->get_subcommands([](const CLI::App*) { return true; })) todo.push_back(s);
    const std::string path = a == &app ? "(global)" : command_path_of(a);
    nlohmann::json list = nlohmann::json::array();
    for (const CLI::Option* o : a->get_options()) {
      if (is_meta_option(o)) continue;
      const bool positional = o->get_positional() && !o->nonpositional();
      std::vector<std::string> names;
      for (const auto& l : o->get_lnames()) names.push_back("--" + l);
      for (const auto& s : o->get_snames()) names.push_back("-" + s);
      if (positional) names.push_back(o->get_name(true, false));
      const std::string name = positional ? o->get_name(true, false) : o->get_name();
      list.push_back({{"name", name}, {"names", names}, {"old_names", old_names_of(o)}, {"help", o->get_description()},
                      {"group", o->get_group()}, {"positional", positional}, {"flag", o->get_expected_min() == 0},
                      {"required", o->get_required()}, {"default", o->get_default_str()}});
      if (!positional) users[name].push_back(path);
    }
    if (a != &app || !list.empty()) cmds[path] = list;
  }
  if (json) return nlohmann::json{{"commands", cmds}}.dump(2) + "\n";
  std::string out = "Every option name and the commands that take it (old names still work, with a note):\n\n";
  for (const auto& [name, where] : users) {
    std::string line = "  " + name;
    line.resize(std::max<std::size_t>(line.size() + 1, 24), ' ');
    line += join(where, ", ");
    out += line + "\n";
  }
  out += "\nOld names:\n";
  for (const Rename& r : renames()) out += "  " + std::string(r.old_name) + " -> " + r.name + " (" + r.command + ")\n";
  return out;
}

}  // namespace mneu::cli
