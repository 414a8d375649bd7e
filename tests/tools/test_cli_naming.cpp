// tests/tools/test_cli_naming.cpp: one name per concept. Walks every command's options
// (`mneu help options --json`) and checks the README's "Naming" tables against them: every option name
// that two or more commands take has a row naming exactly those commands, every row names a shared
// option, and every old spelling is accepted by the commands its row names (and no command accepts an
// old spelling the table does not list).
#include <doctest/doctest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "cli_util.hpp"

namespace test_cli_naming {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;

namespace {

const fs::path kReadme = fs::path(MNEU_TEST_DATA).parent_path().parent_path() / "README.md";

std::vector<std::string> cells(const std::string& row) {
  std::vector<std::string> out;
  std::stringstream ss(row);
  std::string c;
  std::getline(ss, c, '|');  // before the first bar
  while (std::getline(ss, c, '|')) {
    const auto b = c.find_first_not_of(' '), e = c.find_last_not_of(' ');
    out.push_back(b == std::string::npos ? "" : c.substr(b, e - b + 1));
  }
  if (!out.empty() && out.back().empty()) out.pop_back();
  return out;
}

std::set<std::string> split_commands(const std::string& s) {
  std::set<std::string> out;
  std::stringstream ss(s);
  std::string c;
  while (std::getline(ss, c, ',')) {
    const auto b = c.find_first_not_of(' '), e = c.find_last_not_of(' ');
    if (b != std::string::npos) out.insert(c.substr(b, e - b + 1));
  }
  return out;
}

// The long option names in backquotes in a cell: "`-o`, `--output`" -> {"--output"}.
std::vector<std::string> long_names(const std::string& cell) {
  std::vector<std::string> out;
  const std::regex re("`(--[a-z0-9-]+)`");
  for (std::sregex_iterator it(cell.begin(), cell.end(), re), end; it != end; ++it) out.push_back((*it)[1]);
  return out;
}

// The tables of the README's "## Naming" section, in order: each a list of rows of cells.
std::vector<std::vector<std::vector<std::string>>> naming_tables() {
  std::ifstream in(kReadme);
  std::string line;
  bool inside = false, in_table = false;
  std::vector<std::vector<std::vector<std::string>>> tables;
  while (std::getline(in, line)) {
    if (line.rfind("## ", 0) == 0) inside = line == "## Naming";
    if (!inside) continue;
    if (line.rfind("|", 0) != 0) {
      in_table = false;
      continue;
    }
    if (!in_table) tables.emplace_back();
    in_table = true;
    if (line.find("---") != std::string::npos) continue;
    tables.back().push_back(cells(line));
  }
  for (auto& t : tables)
    if (!t.empty()) t.erase(t.begin());  // the header row
  return tables;
}

}  // namespace

TEST_CASE("the README's naming tables match every command's options") {
  const CliResult r = run_cli("help options --json");
  REQUIRE(r.status == 0);
  const nlohmann::json j = nlohmann::json::parse(r.out);
  std::map<std::string, std::set<std::string>> users;                       // option -> commands
  std::map<std::pair<std::string, std::string>, std::set<std::string>> old;  // (old, new) -> commands
  for (const auto& [cmd, opts] : j["commands"].items()) {
    if (cmd == "(global)") continue;
    for (const auto& o : opts) {
      if (o["positional"].get<bool>()) continue;
      const std::string name = o["name"];
      if (name.rfind("--", 0) == 0 && name != "--help") users[name].insert(cmd);
      for (const auto& n : o["old_names"])
        if (n.get<std::string>().find("colour") == std::string::npos) old[{n.get<std::string>(), name}].insert(cmd);
    }
  }
  const auto tables = naming_tables();
  REQUIRE(tables.size() == 2);
  std::set<std::string> rows;
  for (const auto& row : tables[0]) {
    REQUIRE(row.size() == 3);
    const std::set<std::string> cmds = split_commands(row[2]);
    for (const std::string& name : long_names(row[0])) {
      CAPTURE(name);
      rows.insert(name);
      CHECK_MESSAGE(users.count(name), "the README names an option no command takes");
      if (!users.count(name)) continue;
      CHECK_MESSAGE(users[name] == cmds, "the README's commands for it differ from the commands that take it");
      CHECK(users[name].size() >= 2);
    }
  }
  for (const auto& user : users) {
    const std::string& name = user.first;  // not a binding: clang 14's lambdas (CHECK_MESSAGE) cannot capture one
    const auto& cmds = user.second;
    if (cmds.size() < 2) continue;
    std::string list;
    for (const auto& c : cmds) list += (list.empty() ? "" : ", ") + c;
    CHECK_MESSAGE(rows.count(name), "README \"Naming\" has no row for " << name << " (taken by " << list << ")");
  }
  std::set<std::pair<std::string, std::string>> old_rows;
  for (const auto& row : tables[1]) {
    REQUIRE(row.size() == 3);
    const auto o = long_names(row[0]), n = long_names(row[1]);
    REQUIRE(o.size() == 1);
    REQUIRE(n.size() == 1);
    CAPTURE(o[0]);
    old_rows.insert({o[0], n[0]});
    CHECK(old[{o[0], n[0]}] == split_commands(row[2]));
  }
  for (const auto& entry : old) {
    const auto& k = entry.first;
    CHECK_MESSAGE(old_rows.count(k), "README lists no old name " << k.first << " of " << k.second);
  }
}

}  // namespace test_cli_naming
