#include <doctest/doctest.h>

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include "fixtures.hpp"
#include <mneu/core/atomic_file.hpp>
#include <mneu/mesh/ply.hpp>

namespace test_cli_config {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using nlohmann::json;

namespace {
fs::path fresh(const std::string& name) { return test_fixtures::fresh_dir("cli_config", name); }
void write(const fs::path& p, const std::string& s) { std::ofstream(p) << s; }
}  // namespace

TEST_CASE("--config: keys mirror the long options, the command line overrides them") {
  const fs::path d = fresh("keys");
  const std::string npy = test_fixtures::sphere_npy(d);
  // threshold 0.2 from the file makes a smaller sphere than the default 0.
  write(d / "c.json", json{{"grid", npy}, {"output", (d / "a.ply").string()}, {"threshold", -0.2}, {"quiet", true}}.dump());
  CHECK(run_cli("--config " + (d / "c.json").string() + " extract").status == 0);
  CHECK(run_cli("extract --grid " + npy + " -o " + (d / "b.ply").string() + " --threshold -0.2 -q").status == 0);
  CHECK(mneu::read_file((d / "a.ply").string()) == mneu::read_file((d / "b.ply").string()));
  // The command line wins: the output and the threshold.
  CHECK(run_cli("--config " + (d / "c.json").string() + " extract -o " + (d / "c.ply").string() + " --threshold 0").status == 0);
  CHECK(fs::exists(d / "c.ply"));
  CHECK(run_cli("extract --grid " + npy + " -o " + (d / "d.ply").string() + " -q").status == 0);
  CHECK(mneu::read_file((d / "c.ply").string()) == mneu::read_file((d / "d.ply").string()));
  // TOML, flat keys.
  write(d / "c.toml", "grid = \"" + npy + "\"\noutput = \"" + (d / "e.ply").string() + "\"\nthreshold = -0.2\nquiet = true\n");
  CHECK(run_cli("--config " + (d / "c.toml").string() + " extract").status == 0);
  CHECK(mneu::read_file((d / "e.ply").string()) == mneu::read_file((d / "b.ply").string()));
}

TEST_CASE("--config: unknown keys, wrong kinds and bad JSON are errors naming the file and the key") {
  const fs::path d = fresh("bad");
  const std::string npy = test_fixtures::sphere_npy(d);
  write(d / "u.json", json{{"grid", npy}, {"output", (d / "x.ply").string()}, {"iterz", 3}}.dump());
  auto r = run_cli("--config " + (d / "u.json").string() + " extract");
  CHECK(r.status == 1);
  CHECK(r.out.find("u.json") != std::string::npos);
  CHECK(r.out.find("key 'iterz'") != std::string::npos);
  CHECK(!fs::exists(d / "x.ply"));
  write(d / "f.json", json{{"grid", npy}, {"output", (d / "x.ply").string()}, {"force", 1}}.dump());
  r = run_cli("--config " + (d / "f.json").string() + " extract");
  CHECK(r.status == 1);
  CHECK(r.out.find("key 'force'") != std::string::npos);
  write(d / "j.json", "{\"grid\": ");
  r = run_cli("--config " + (d / "j.json").string() + " extract");
  CHECK(r.status == 1);
  CHECK(r.out.find("not valid JSON") != std::string::npos);
  write(d / "n.json", "{\"grid\": \"" + npy + "\", \"res\": 1e400}");  // too large for a double
  r = run_cli("--config " + (d / "n.json").string() + " extract");
  CHECK(r.status == 1);
  CHECK(r.out.find("n.json") != std::string::npos);
  CHECK(r.out.find("not valid JSON") != std::string::npos);
  CHECK(run_cli("--config " + (d / "none.json").string() + " extract").status != 0);
}

TEST_CASE("--run-dir records the resolved options and the log, and relative outputs land in it") {
  const fs::path d = fresh("run");
  const std::string npy = test_fixtures::sphere_npy(d);
  const fs::path rd = d / "run1";
  auto r = run_cli("--run-dir " + rd.string() + " extract --grid " + npy + " -o mesh.ply --res 12");
  CHECK(r.status == 0);
  CHECK(fs::exists(rd / "mesh.ply"));
  const json c = json::parse(mneu::read_file((rd / "config.json").string()));
  CHECK(c["command"] == json::array({"extract"}));
  CHECK(c["options"]["res"] == 12);           // given
  CHECK(c["options"]["threshold"] == 0);      // a default
  CHECK(c["options"]["force"] == false);      // a flag left off
  CHECK(c["options"]["output"] == (rd / "mesh.ply").string());
  CHECK(c["options"].contains("threads"));    // globals too
  const std::string log = mneu::read_file((rd / "log.txt").string());
  CHECK(log.find("mesh.ply") != std::string::npos);
  // The record is itself a config file that reproduces the run.
  r = run_cli("--config " + (rd / "config.json").string() + " extract -o " + (d / "again.ply").string());
  CHECK(r.status == 0);
  CHECK(mneu::read_file((d / "again.ply").string()) == mneu::read_file((rd / "mesh.ply").string()));
  // A recorded config is for its own command only.
  CHECK(run_cli("--config " + (rd / "config.json").string() + " gradcheck --op matmul").status == 1);
}

}  // namespace test_cli_config
