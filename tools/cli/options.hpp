#pragma once
// tools/cli/options.hpp: how every subcommand declares its options, so that all of them read, check and
// explain their values the same way.
//
//   opt(sub, "--iters", o.iters, "iterations").min(1);
//   opt(sub, "--mode", o.mode, "what the edit changes").choices({{"geometry"}, {"color", {"colour"}}, {"both"}});
//   flag(sub, "--force", o.force, "overwrite existing outputs");
//
// - The default shown in --help and recorded by --run-dir is the bound variable's value when the option
//   is declared: bind an option to a field of a library options struct (tools/cli/bind.hpp) and the
//   library's default is the CLI's, written once.
// - Values are checked when parsed, with messages in mneu's voice ("--iters must be a whole number
//   >= 1, got 'abc'"): whole numbers for integer variables, finite numbers for floating-point ones,
//   the bounds given by min/max/above/range, and fixed sets of choices (aliases are replaced by their
//   value; help lists the set). A bad value is a usage error (exit 2).
// - Names: one name per concept across subcommands (README "Naming"). An old spelling of a renamed
//   option stays accepted and prints a note (renames(): the table in options.cpp); every name with
//   "color" is also accepted spelled "colour", and the reverse.
#include <CLI/CLI.hpp>
#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <type_traits>
#include <vector>

namespace mneu::cli {

// One value of a fixed set, and the other spellings that mean it.
struct Choice {
  std::string value;
  std::vector<std::string> aliases = {};
};

// What a value must be; shared by the option's validator and its help text.
struct ValueRule {
  enum Kind { Text, Whole, Real } kind = Text;
  std::string option;   // the canonical name, for messages
  std::string command;  // the command path it belongs to ("edit", "bench train")
  double lo = -std::numeric_limits<double>::infinity(), hi = std::numeric_limits<double>::infinity();
  bool lo_open = false, hi_open = false;
  double type_min = -std::numeric_limits<double>::infinity(), type_max = std::numeric_limits<double>::infinity();
  std::vector<Choice> choices;
  std::string extra;  // an exception to the bounds, e.g. "-1" for "automatic"
  std::string type_text() const;
  // Empty when `value` is acceptable (it may be rewritten: a choice's alias becomes its value).
  std::string check(std::string& value) const;
};

class Opt {
 public:
  Opt(CLI::Option* o, std::shared_ptr<ValueRule> rule);
  Opt& min(double v);                  // >= v
  Opt& above(double v);                // > v
  Opt& max(double v);                  // <= v
  Opt& below(double v);                // < v
  Opt& range(double lo, double hi) { return min(lo).max(hi); }
  Opt& allow(const std::string& value);  // one more accepted value outside the bounds ("-1": automatic)
  Opt& choices(std::vector<Choice> c);
  Opt& required();
  Opt& group(const std::string& heading);  // the help section it is listed in
  Opt& list();                             // several values, comma separated ("7,8,9") or repeated
  CLI::Option* operator->() const { return o_; }
  CLI::Option* get() const { return o_; }

 private:
  Opt& bound(bool upper, double v, bool open);
  CLI::Option* o_;
  std::shared_ptr<ValueRule> rule_;
};

namespace detail {
template <class T> struct value_of { using type = T; };
template <class T> struct value_of<std::optional<T>> { using type = T; };
template <class T> struct value_of<std::vector<T>> { using type = typename value_of<T>::type; };

// The full list of names: the given ones, old spellings of a renamed option, colour/color variants.
std::string all_names(CLI::App& app, const std::string& names);
Opt finish(CLI::App& app, CLI::Option* o, std::shared_ptr<ValueRule> rule);
}  // namespace detail

template <class T>
Opt opt(CLI::App& app, const std::string& names, T& var, const std::string& help) {
  using V = typename detail::value_of<T>::type;
  auto rule = std::make_shared<ValueRule>();
  if constexpr (std::is_integral_v<V> && !std::is_same_v<V, bool>) {
    rule->kind = ValueRule::Whole;
    rule->type_min = double(std::numeric_limits<V>::lowest());
    rule->type_max = double(std::numeric_limits<V>::max());
  } else if constexpr (std::is_floating_point_v<V>) {
    rule->kind = ValueRule::Real;
  }
  CLI::Option* o = app.add_option(detail::all_names(app, names), var, help);
  return detail::finish(app, o, std::move(rule));
}

// An option naming one value of an enum: `values` are its spellings (the first of each listed in help).
template <class E>
Opt opt_enum(CLI::App& app, const std::string& names, E& var, std::vector<std::pair<std::string, E>> values,
             const std::string& help) {
  std::string current;
  std::vector<Choice> choices;
  for (const auto& [text, v] : values) {
    if (v == var && current.empty()) current = text;
    choices.push_back({text});
  }
  CLI::Option* o = app.add_option_function<std::string>(
      detail::all_names(app, names),
      [&var, values](const std::string& s) {
        for (const auto& [text, v] : values)
          if (text == s) var = v;
      },
      help);
  Opt r = detail::finish(app, o, std::make_shared<ValueRule>());
  o->default_str(current);
  return r.choices(std::move(choices));
}

// An option without a value (given: true).
Opt flag(CLI::App& app, const std::string& names, bool& var, const std::string& help);

// The examples footer of a subcommand's help ("mneu help CMD" shows it too).
void examples(CLI::App& app, const std::vector<std::string>& lines);

// The command path of a subcommand: "edit", "bench train".
std::string command_path_of(const CLI::App* app);

// An old spelling of an option: `old_name` of `name` in `command`.
struct Rename {
  const char* command;
  const char* old_name;
  const char* name;
};
const std::vector<Rename>& renames();
// The old spellings that `o` accepts.
std::vector<std::string> old_names_of(const CLI::Option* o);
// Notes for old spellings used on the command line (argv after the program name) in the chosen command.
std::vector<std::string> old_spelling_notes(CLI::App& cmd, const std::vector<std::string>& args);

// --help, --help-all, --version, --config: options about mneu itself rather than a command's.
bool is_meta_option(const CLI::Option* o);
// The strings of `v` with `sep` between them.
std::string join(const std::vector<std::string>& v, const std::string& sep);

// The nearest of `candidates` to `word` by edit distance, when near enough to be a typo; else "".
std::string nearest(const std::string& word, const std::vector<std::string>& candidates);

// The help layout: option groups, old spellings hidden from the names column, and each subcommand's
// footer followed by the global options.
class HelpFormatter : public CLI::Formatter {
 public:
  std::string make_option_name(const CLI::Option* o, bool positional) const override;
  std::string make_option_opts(const CLI::Option* o) const override;
  std::string make_option_desc(const CLI::Option* o) const override;
  std::string make_footer(const CLI::App* app) const override;
  std::string make_help(const CLI::App* app, std::string name, CLI::AppFormatMode mode) const override;
};

}  // namespace mneu::cli
