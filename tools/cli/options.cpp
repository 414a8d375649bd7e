#include "options.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <map>
#include <sstream>

namespace mneu::cli {

namespace {

// Every option declared through opt()/flag(), with what its value must be (for help and messages).
std::map<const CLI::Option*, std::shared_ptr<ValueRule>>& rules() {
  static std::map<const CLI::Option*, std::shared_ptr<ValueRule>> r;
  return r;
}

std::string num(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

std::string lower_bound_text(const ValueRule& r) { return (r.lo_open ? "> " : ">= ") + num(r.lo); }
std::string upper_bound_text(const ValueRule& r) { return (r.hi_open ? "< " : "<= ") + num(r.hi); }

std::string bounds_text(const ValueRule& r) {
  const bool has_lo = std::isfinite(r.lo), has_hi = std::isfinite(r.hi);
  std::string s;
  if (has_lo && has_hi && !r.lo_open && !r.hi_open) s = "in [" + num(r.lo) + ", " + num(r.hi) + "]";
  else if (has_lo && has_hi) s = lower_bound_text(r) + " and " + upper_bound_text(r);
  else if (has_lo) s = lower_bound_text(r);
  else if (has_hi) s = upper_bound_text(r);
  if (!r.extra.empty()) s += (s.empty() ? "" : ", or ") + r.extra;
  return s;
}

std::string choices_text(const ValueRule& r) {
  std::string s;
  for (std::size_t i = 0; i < r.choices.size(); ++i) s += (i ? ", " : "") + r.choices[i].value;
  return s;
}

std::string what_it_must_be(const ValueRule& r) {
  const std::string b = bounds_text(r);
  const std::string kind = r.kind == ValueRule::Whole ? "a whole number" : "a number";
  return "must be " + kind + (b.empty() ? "" : " " + b);
}

// Parses a whole number or a finite number; false if `s` is neither.
bool parse_number(const std::string& s, ValueRule::Kind kind, double& v) {
  if (s.empty() || std::isspace(static_cast<unsigned char>(s.front()))) return false;
  char* end = nullptr;
  errno = 0;
  if (kind == ValueRule::Whole) {
    const long long i = std::strtoll(s.c_str(), &end, 10);
    if (*end != '\0' || errno == ERANGE) return false;
    v = double(i);
    return true;
  }
  v = std::strtod(s.c_str(), &end);
  return *end == '\0' && std::isfinite(v);
}

std::string with_colour_variant(const std::string& name) {
  for (const auto& [a, b] : {std::pair<std::string, std::string>{"color", "colour"}, {"colour", "color"}}) {
    const auto p = name.find(a);
    if (p != std::string::npos) return name.substr(0, p) + b + name.substr(p + a.size());
  }
  return "";
}

std::vector<std::string> split_names(const std::string& names) {
  std::vector<std::string> out;
  std::stringstream ss(names);
  std::string n;
  while (std::getline(ss, n, ',')) out.push_back(n);
  return out;
}

}  // namespace

// ---- ValueRule ----

std::string ValueRule::type_text() const {
  if (!choices.empty()) {
    std::string s = "{";
    for (std::size_t i = 0; i < choices.size(); ++i) s += (i ? "," : "") + choices[i].value;
    return s + "}";
  }
  return kind == Whole ? "N" : kind == Real ? "X" : "TEXT";
}

std::string ValueRule::check(std::string& value) const {
  if (!choices.empty()) {
    for (const Choice& c : choices) {
      if (value == c.value) return "";
      for (const auto& a : c.aliases)
        if (value == a) {
          value = c.value;
          return "";
        }
    }
    std::vector<std::string> all;
    for (const Choice& c : choices) all.push_back(c.value);
    const std::string near = nearest(value, all);
    return "must be one of " + choices_text(*this) + ", got '" + value + "'" +
           (near.empty() ? "" : " (did you mean " + near + "?)");
  }
  if (kind == Text) return "";
  if (!extra.empty() && value == extra) return "";
  double v = 0;
  if (!parse_number(value, kind, v) || v < type_min || v > type_max) {
    const std::string b = bounds_text(*this);
    if (kind == Whole) return "must be a whole number" + (b.empty() ? "" : " " + b) + ", got '" + value + "'";
    return "must be a finite number" + (b.empty() ? "" : " " + b) + ", got '" + value + "'";
  }
  const bool low = lo_open ? !(v > lo) : !(v >= lo), high = hi_open ? !(v < hi) : !(v <= hi);
  if (low || high) return what_it_must_be(*this) + ", got " + value;
  return "";
}

// ---- Opt ----

Opt::Opt(CLI::Option* o, std::shared_ptr<ValueRule> rule) : o_(o), rule_(std::move(rule)) {}

Opt& Opt::bound(bool upper, double v, bool open) {
  (upper ? rule_->hi : rule_->lo) = v;
  (upper ? rule_->hi_open : rule_->lo_open) = open;
  return *this;
}
Opt& Opt::min(double v) { return bound(false, v, false); }
Opt& Opt::above(double v) { return bound(false, v, true); }
Opt& Opt::max(double v) { return bound(true, v, false); }
Opt& Opt::below(double v) { return bound(true, v, true); }
Opt& Opt::allow(const std::string& value) {
  rule_->extra = value;
  return *this;
}
Opt& Opt::choices(std::vector<Choice> c) {
  rule_->choices = std::move(c);
  return *this;
}
Opt& Opt::required() {
  o_->required();
  return *this;
}
Opt& Opt::group(const std::string& heading) {
  o_->group(heading);
  return *this;
}
Opt& Opt::list() {
  // One value per occurrence or comma-separated, so a list never swallows the positional after it.
  o_->delimiter(',')->allow_extra_args(false);
  return *this;
}

namespace detail {

std::string all_names(CLI::App& app, const std::string& names) {
  std::vector<std::string> out = split_names(names);
  const std::string path = command_path_of(&app);
  const std::vector<std::string> given = out;
  for (const auto& n : given) {
    for (const Rename& r : renames())
      if (path == r.command && n == r.name) out.push_back(r.old_name);
  }
  for (const auto& n : std::vector<std::string>(out)) {
    const std::string v = n.rfind("--", 0) == 0 ? with_colour_variant(n) : "";
    if (!v.empty() && std::find(out.begin(), out.end(), v) == out.end()) out.push_back(v);
  }
  std::string s;
  for (std::size_t i = 0; i < out.size(); ++i) s += (i ? "," : "") + out[i];
  return s;
}

Opt finish(CLI::App& app, CLI::Option* o, std::shared_ptr<ValueRule> rule) {
  rule->option = o->get_name();
  rule->command = command_path_of(&app);
  if (o->get_positional() && o->get_lnames().empty()) rule->option = o->get_name(true, false);
  rules()[o] = rule;
  std::weak_ptr<ValueRule> w = rule;
  o->check(CLI::Validator(
      [w](std::string& value) {
        const auto r = w.lock();
        return r ? r->check(value) : std::string();
      },
      ""));
  o->capture_default_str();
  return Opt(o, rule);
}

}  // namespace detail

Opt flag(CLI::App& app, const std::string& names, bool& var, const std::string& help) {
  CLI::Option* o = app.add_flag(detail::all_names(app, names), var, help);
  auto rule = std::make_shared<ValueRule>();
  rule->option = o->get_name();
  rule->command = command_path_of(&app);
  rules()[o] = rule;
  return Opt(o, rule);
}

void examples(CLI::App& app, const std::vector<std::string>& lines) {
  std::string f = "Examples:";
  for (const auto& l : lines) f += "\n  " + l;
  app.footer(f);
}

std::string command_path_of(const CLI::App* app) {
  std::vector<std::string> parts;
  for (const CLI::App* a = app; a && a->get_parent(); a = a->get_parent()) parts.push_back(a->get_name());
  std::string s;
  for (auto it = parts.rbegin(); it != parts.rend(); ++it) s += (s.empty() ? "" : " ") + *it;
  return s;
}

// The naming table's old spellings (README "Naming"): each stays accepted, with a note.
const std::vector<Rename>& renames() {
  static const std::vector<Rename> r = {
      {"train", "--rays", "--batch-rays"},
      {"bench train", "--rays", "--batch-rays"},
      {"bench train", "--views", "--scene-views"},
      {"bench train", "--size", "--scene-size"},
      {"extract", "--eps", "--depth-tol"},
      {"edit", "--depths", "--octree-depths"},
      {"edit", "--iters", "--iters-per-depth"},
      {"demo", "--depths", "--octree-depths"},
      {"demo", "--iters", "--iters-per-depth"},
      {"bench edit", "--depths", "--octree-depths"},
      {"bench edit", "--iters", "--iters-per-depth"},
      {"bench render", "--views", "--orbit"},
      {"grad", "--samples", "--target-samples"},
  };
  return r;
}

std::vector<std::string> old_names_of(const CLI::Option* o) {
  std::vector<std::string> out;
  const auto it = rules().find(o);
  if (it == rules().end()) return out;
  const std::string& path = it->second->command;
  for (const Rename& r : renames()) {
    if (path != r.command || o->get_name() != r.name) continue;
    out.push_back(r.old_name);
    const std::string v = with_colour_variant(r.old_name);
    if (!v.empty()) out.push_back(v);
  }
  return out;
}

std::vector<std::string> old_spelling_notes(CLI::App& cmd, const std::vector<std::string>& args) {
  std::vector<std::string> notes;
  for (const CLI::Option* o : cmd.get_options()) {
    if (o->count() == 0) continue;
    for (const auto& old : old_names_of(o)) {
      const bool used = std::any_of(args.begin(), args.end(),
                                    [&](const std::string& a) { return a == old || a.rfind(old + "=", 0) == 0; });
      if (!used) continue;
      notes.push_back(old + " is the old name of " + o->get_name() + " in `mneu " + command_path_of(&cmd) +
                      "`; it still works, but use " + o->get_name());
      break;
    }
  }
  return notes;
}

std::string nearest(const std::string& word, const std::vector<std::string>& candidates) {
  std::string best;
  std::size_t best_d = std::string::npos;
  for (const auto& c : candidates) {
    // Edit distance with transpositions (optimal string alignment); a candidate that starts with the
    // word (an abbreviation) counts as distance 1.
    const std::size_t n = word.size(), m = c.size();
    std::vector<std::vector<std::size_t>> d(n + 1, std::vector<std::size_t>(m + 1));
    for (std::size_t i = 0; i <= n; ++i) d[i][0] = i;
    for (std::size_t j = 0; j <= m; ++j) d[0][j] = j;
    for (std::size_t i = 1; i <= n; ++i)
      for (std::size_t j = 1; j <= m; ++j) {
        d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + (word[i - 1] == c[j - 1] ? 0 : 1)});
        if (i > 1 && j > 1 && word[i - 1] == c[j - 2] && word[i - 2] == c[j - 1]) d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
      }
    std::size_t dist = d[n][m];
    if (word.size() >= 3 && c.rfind(word, 0) == 0) dist = std::min<std::size_t>(dist, 1);
    // An option whose last word is the one given (--up for --orbit-up) is what was meant, before any
    // option it merely begins (--up-steps).
    if (word.size() > 2 && word.rfind("--", 0) == 0 && c.size() > word.size() &&
        c.compare(c.size() - (word.size() - 1), word.size() - 1, "-" + word.substr(2)) == 0)
      dist = 0;
    if (dist < best_d) best_d = dist, best = c;
  }
  const std::size_t core = word.size() > 2 && word.rfind("--", 0) == 0 ? word.size() - 2 : word.size();
  const std::size_t limit = std::max<std::size_t>(1, std::min<std::size_t>(3, (core + 2) / 3));
  return best_d <= limit ? best : "";
}

// ---- help ----

std::string HelpFormatter::make_option_name(const CLI::Option* o, bool positional) const {
  if (positional) return o->get_name(true, false);
  const std::vector<std::string> old = old_names_of(o);
  std::string s;
  for (const auto& n : o->get_snames()) s += (s.empty() ? "-" : ",-") + n;
  for (const auto& n : o->get_lnames()) {
    const std::string dashed = "--" + n;
    if (std::find(old.begin(), old.end(), dashed) != old.end()) continue;
    if (n.find("colour") != std::string::npos) continue;  // the "color" spelling is listed; both work
    s += (s.empty() ? "" : ",") + dashed;
  }
  return s;
}

namespace {
bool is_flag(const CLI::Option* o) { return o->get_expected_min() == 0; }  // as CLI11 tells flags in config files
}  // namespace

std::string HelpFormatter::make_option_opts(const CLI::Option* o) const {
  if (is_flag(o)) return "";
  const auto it = rules().find(o);
  std::string s = " " + (it != rules().end() ? it->second->type_text() : o->get_type_name());
  if (o->get_expected_max() > 1) s += ",...";
  if (o->get_required()) s += " REQUIRED";
  return s;
}

std::string HelpFormatter::make_option_desc(const CLI::Option* o) const {
  std::string d = o->get_description();
  if (is_flag(o)) return d;
  std::vector<std::string> notes;
  const auto it = rules().find(o);
  if (it != rules().end()) {
    const std::string b = it->second->choices.empty() ? bounds_text(*it->second) : "";
    if (!b.empty()) notes.push_back(b);
  }
  std::string def = o->get_default_str();
  if (def.size() >= 2 && def.front() == '[' && def.back() == ']') def = def.substr(1, def.size() - 2);
  if (!def.empty() && !o->get_required()) notes.push_back("default " + def);
  if (notes.empty()) return d;
  std::string n;
  for (std::size_t i = 0; i < notes.size(); ++i) n += (i ? "; " : "") + notes[i];
  return d + " (" + n + ")";
}

std::string HelpFormatter::make_help(const CLI::App* app, std::string name, CLI::AppFormatMode mode) const {
  std::string h = CLI::Formatter::make_help(app, std::move(name), mode);
  for (std::size_t p; (p = h.find("\n\n\n")) != std::string::npos;) h.erase(p, 1);  // one blank line between groups
  return h;
}

std::string HelpFormatter::make_footer(const CLI::App* app) const {
  std::string f = app->get_footer();
  if (app->get_parent()) {
    const std::string path = command_path_of(app);
    f += std::string(f.empty() ? "" : "\n\n") +
         "Global options (before or after the command; mneu --help): --threads N, --seed S, --quiet, "
         "--config FILE, --run-dir DIR, --check-numerics.";
    bool has_colour = false, has_old = false;
    for (const CLI::Option* o : app->get_options()) {
      for (const auto& n : o->get_lnames()) has_colour = has_colour || n.find("colour") != std::string::npos;
      has_old = has_old || !old_names_of(o).empty();
    }
    if (has_colour) f += "\nEvery option spelled with \"color\" also works spelled \"colour\".";
    if (has_old) {
      f += "\nOld names, still accepted with a note:";
      for (const CLI::Option* o : app->get_options())
        for (const auto& n : old_names_of(o))
          if (n.find("colour") == std::string::npos) f += " " + n + " (now " + o->get_name() + ")";
    }
  }
  return f.empty() ? std::string() : f + "\n";
}

bool is_meta_option(const CLI::Option* o) {
  for (const auto& l : o->get_lnames())
    if (l == "help" || l == "help-all" || l == "version" || l == "config") return true;
  return false;
}

std::string join(const std::vector<std::string>& v, const std::string& sep) {
  std::string s;
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? sep : "") + v[i];
  return s;
}

}  // namespace mneu::cli
