#include "config.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>

#include <mneu/core/error.hpp>
#include "options.hpp"

namespace mneu::cli {

namespace {

namespace fs = std::filesystem;

// The name an option has in config files and in config.json: its first long name, else its positional name.
std::string key_of(const CLI::Option* o) {
  if (!o->get_lnames().empty()) return o->get_lnames().front();
  if (o->get_positional()) return o->get_name();
  if (!o->get_snames().empty()) return o->get_snames().front();
  return o->get_name();
}

CLI::Option* find_key(CLI::App& app, const std::string& key) {
  for (CLI::Option* o : app.get_options()) {
    if (is_meta_option(o)) continue;
    for (const auto& l : o->get_lnames())
      if (l == key) return o;
    if (o->get_positional() && o->get_name() == key) return o;
    if (key.size() == 1)
      for (const auto& s : o->get_snames())
        if (s == key) return o;
  }
  return nullptr;
}

std::vector<std::string> command_path(CLI::App& root) {
  std::vector<std::string> path;
  CLI::App* a = &root;
  while (true) {
    const auto subs = a->get_subcommands();
    if (subs.empty()) break;
    a = subs.front();
    path.push_back(a->get_name());
  }
  return path;
}

std::string scalar_input(const nlohmann::json& v, const std::string& file, const std::string& where) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_boolean()) return v.get<bool>() ? "true" : "false";
  if (v.is_number()) return v.dump();  // shortest form that reads back exactly
  throw Error(file, where, std::string("expected a string, number or bool, got ") + v.type_name());
}

// A string that is exactly a finite number becomes a JSON number, else it stays a string.
nlohmann::json typed(const std::string& s) {
  if (s.empty()) return s;
  const char* b = s.c_str();
  char* e = nullptr;
  errno = 0;
  const long long i = std::strtoll(b, &e, 10);
  if (e && *e == '\0' && errno == 0) return i;
  e = nullptr;
  const double d = std::strtod(b, &e);
  if (e && *e == '\0' && std::isfinite(d) && s.find_first_of("xXpP") == std::string::npos) return d;
  return s;
}

// TOML (flat `key = value` lines, read by CLI11's own parser) as a JSON object of strings and bools.
nlohmann::json toml_object(std::istream& in, const std::string& file) {
  CLI::ConfigTOML toml;
  const auto items = toml.from_config(in);
  nlohmann::json j = nlohmann::json::object();
  for (const auto& it : items) {
    if (it.name == "++" || it.name == "--" || !it.parents.empty())
      throw Error(file, "key '" + it.fullname() + "'", "TOML sections are not supported: write flat `key = value` lines");
    auto conv = [](const std::string& s) -> nlohmann::json {
      if (s == "true") return true;
      if (s == "false") return false;
      return s;
    };
    if (it.inputs.size() == 1) j[it.name] = conv(it.inputs[0]);
    else {
      nlohmann::json a = nlohmann::json::array();
      for (const auto& s : it.inputs) a.push_back(conv(s));
      j[it.name] = a;
    }
  }
  return j;
}

}  // namespace

CLI::App* chosen_command(CLI::App& root) {
  CLI::App* a = &root;
  while (!a->get_subcommands().empty()) a = a->get_subcommands().front();
  return a;
}

std::vector<CLI::ConfigItem> config_items(const nlohmann::json& j_in, CLI::App& root, const std::string& file) {
  if (!j_in.is_object()) throw Error(file, "", std::string("expected a JSON object of options, got ") + j_in.type_name());
  const std::vector<std::string> path = command_path(root);
  CLI::App* cmd = chosen_command(root);
  const std::string cmd_name = path.empty() ? "mneu" : "mneu " + join(path, " ");
  const nlohmann::json* j = &j_in;
  // A config.json written by --run-dir: {"command": [...], "argv": [...], "options": {...}}.
  if (j_in.contains("options") && j_in.contains("command") && j_in["options"].is_object()) {
    std::vector<std::string> c;
    if (j_in["command"].is_array())
      for (const auto& s : j_in["command"])
        if (s.is_string()) c.push_back(s.get<std::string>());
    if (c != path)
      throw Error(file, "key 'command'", "records the command '" + join(c, " ") + "', but this run is '" + join(path, " ") + "'");
    j = &j_in["options"];
  }
  std::vector<CLI::ConfigItem> items;
  for (const auto& [key_raw, v] : j->items()) {
    std::string key = key_raw;
    for (auto& ch : key)
      if (ch == '_') ch = '-';
    const std::string where = "key '" + key_raw + "'";
    if (key == "config") throw Error(file, where, "a config file cannot name another config file");
    if (key == "command" || key == "argv") continue;  // metadata of a resolved config.json (flat form)
    CLI::ConfigItem item;
    CLI::Option* o = cmd != &root ? find_key(*cmd, key) : nullptr;
    if (o) item.parents = path;
    else o = find_key(root, key);
    if (!o) {
      std::vector<std::string> names;
      for (CLI::Option* op : cmd->get_options())
        if (!is_meta_option(op)) names.push_back(key_of(op));
      if (cmd != &root)
        for (CLI::Option* op : root.get_options())
          if (!is_meta_option(op)) names.push_back(key_of(op));
      throw Error(file, where, "is not an option of `" + cmd_name + "` (expected one of: " + join(names, ", ") + ")");
    }
    item.name = key_of(o);
    const bool flag = o->get_expected_min() == 0;  // as CLI11 tells flags in config files
    if (v.is_null()) continue;  // null = the default (config.json records unset options as null)
    if (flag) {
      if (!v.is_boolean()) throw Error(file, where, std::string("is a flag: expected true or false, got ") + v.type_name());
      if (!v.get<bool>()) continue;  // false = the flag left off
      item.inputs = {"true"};
    } else if (v.is_array()) {
      if (o->get_items_expected_max() <= 1)
        throw Error(file, where, "takes one value, got an array");
      for (std::size_t i = 0; i < v.size(); ++i) item.inputs.push_back(scalar_input(v[i], file, where + " item " + std::to_string(i)));
      if (item.inputs.empty()) continue;
    } else {
      item.inputs = {scalar_input(v, file, where)};
      // A value equal to the default is no value: options that exclude each other stay unset.
      if (item.inputs[0] == o->get_default_str()) continue;
    }
    items.push_back(std::move(item));
  }
  return items;
}

std::vector<CLI::ConfigItem> JsonConfig::from_config(std::istream& input) const {
  std::string file = "config file";
  if (auto* c = root_->get_config_ptr(); c && !c->results().empty()) file = c->results().front();
  std::string ext = fs::path(file).extension().string();
  for (auto& ch : ext) ch = char(std::tolower(static_cast<unsigned char>(ch)));
  nlohmann::json j;
  if (ext == ".toml") {
    j = toml_object(input, file);
  } else {
    std::stringstream ss;
    ss << input.rdbuf();
    try {
      j = nlohmann::json::parse(ss.str());
    } catch (const nlohmann::json::parse_error& e) {
      throw Error(file, "byte " + std::to_string(e.byte), std::string("is not valid JSON: ") + e.what());
    } catch (const nlohmann::json::exception& e) {  // a number too large for a double (out_of_range 406)
      throw Error(file, "", std::string("is not valid JSON: ") + e.what());
    }
  }
  return config_items(j, *root_, file);
}

nlohmann::json resolved_config(CLI::App& root, const std::vector<std::string>& argv) {
  nlohmann::json opts = nlohmann::json::object();
  auto add = [&](CLI::App& app) {
    for (CLI::Option* o : app.get_options()) {
      if (is_meta_option(o)) continue;
      const std::string key = key_of(o);
      const bool flag = o->get_expected_min() == 0;  // as CLI11 tells flags in config files
      if (flag) {
        bool b = o->count() > 0;
        if (b) {
          try {
            b = o->as<bool>();
          } catch (const std::exception&) {
          }
        }
        opts[key] = b;
        continue;
      }
      std::vector<std::string> vals;
      if (o->count() > 0) {
        vals = o->results();
      } else {
        std::string d = o->get_default_str();
        if (!d.empty()) {
          if (o->get_items_expected_max() > 1 && d.size() >= 2 && d.front() == '[' && d.back() == ']') {
            std::stringstream ss(d.substr(1, d.size() - 2));
            std::string tok;
            while (std::getline(ss, tok, ',')) vals.push_back(tok);
          } else {
            vals.push_back(d);
          }
        }
      }
      if (vals.empty()) {
        opts[key] = nullptr;
      } else if (o->get_items_expected_max() > 1) {
        nlohmann::json a = nlohmann::json::array();
        for (const auto& s : vals) a.push_back(typed(s));
        opts[key] = a;
      } else {
        opts[key] = typed(vals.back());
      }
    }
  };
  CLI::App* cmd = chosen_command(root);
  if (cmd != &root) add(*cmd);
  add(root);
  opts.erase("run-dir");  // where this record lives, not part of what the run did
  return {{"command", command_path(root)}, {"argv", argv}, {"options", opts}};
}

std::string JsonConfig::to_config(const CLI::App*, bool, bool, std::string) const {
  return resolved_config(*root_, {}).dump(2) + "\n";
}

void redirect_outputs(CLI::App& cmd, const std::string& dir) {
  for (CLI::Option* o : cmd.get_options()) {
    bool out = false;
    for (const auto& l : o->get_lnames())
      for (const auto& n : run_dir_output_options()) out = out || l == n;
    if (!out || o->count() == 0) continue;
    std::vector<std::string> vals = o->results();
    bool changed = false;
    for (auto& v : vals) {
      if (v.empty() || fs::path(v).is_absolute()) continue;
      const fs::path p = fs::path(dir) / v;
      std::error_code ec;
      if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
      v = p.string();
      changed = true;
    }
    if (!changed) continue;
    o->clear();
    for (const auto& v : vals) o->add_result(v);
    o->run_callback();
  }
}

// ---- LogTee ----

struct LogTee::Impl {
  int log_fd = -1;
  int saved[2] = {-1, -1};
  std::thread readers[2];
  std::mutex mu;
  std::string pending[2];
  bool done = false;

  void write_all(int fd, const char* p, std::size_t n) {
    while (n > 0) {
      const ssize_t w = ::write(fd, p, n);
      if (w < 0) {
        if (errno == EINTR) continue;
        return;
      }
      p += w;
      n -= std::size_t(w);
    }
  }
  // The log keeps lines; a carriage return starts the line over (terminal progress), ESC[K is dropped.
  void to_log(int k, const char* p, std::size_t n) {
    std::lock_guard<std::mutex> lock(mu);
    std::string& pend = pending[k];
    for (std::size_t i = 0; i < n; ++i) {
      const char c = p[i];
      if (c == '\r') {
        pend.clear();
      } else if (c == '\n') {
        pend.push_back('\n');
        write_all(log_fd, pend.data(), pend.size());
        pend.clear();
      } else {
        pend.push_back(c);
        if (pend.size() >= 3 && pend.compare(pend.size() - 3, 3, "\033[K") == 0) pend.resize(pend.size() - 3);
      }
    }
  }
};

LogTee::LogTee(const std::string& path) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.log_fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (m.log_fd < 0) throw Error(path, "", std::string("cannot open the log for writing: ") + std::strerror(errno));
  std::fflush(stdout);
  std::fflush(stderr);
  for (int k = 0; k < 2; ++k) {
    const int fd = k + 1;
    int p[2];
    if (::pipe(p) != 0) throw Error(path, "", std::string("pipe: ") + std::strerror(errno));
    m.saved[k] = ::dup(fd);
    ::fcntl(m.saved[k], F_SETFD, FD_CLOEXEC);
    ::fcntl(p[0], F_SETFD, FD_CLOEXEC);
    ::dup2(p[1], fd);
    ::close(p[1]);
    const int rd = p[0];
    m.readers[k] = std::thread([&m, k, rd] {
      char buf[4096];
      while (true) {
        const ssize_t n = ::read(rd, buf, sizeof buf);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;
        m.write_all(m.saved[k], buf, std::size_t(n));
        m.to_log(k, buf, std::size_t(n));
      }
      ::close(rd);
    });
  }
  // Unbuffered-ish stdout so the log's order follows the run.
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
}

void LogTee::finish() {
  if (!impl_ || impl_->done) return;
  Impl& m = *impl_;
  m.done = true;
  std::fflush(stdout);
  std::fflush(stderr);
  for (int k = 0; k < 2; ++k) ::dup2(m.saved[k], k + 1);  // closes the pipes' write ends: readers see EOF
  for (int k = 0; k < 2; ++k)
    if (m.readers[k].joinable()) m.readers[k].join();
  for (int k = 0; k < 2; ++k) {
    if (!m.pending[k].empty()) m.write_all(m.log_fd, m.pending[k].data(), m.pending[k].size());
    ::close(m.saved[k]);
  }
  ::close(m.log_fd);
}

LogTee::~LogTee() { finish(); }

}  // namespace mneu::cli
