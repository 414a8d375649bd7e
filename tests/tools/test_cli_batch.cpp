#include <doctest/doctest.h>

#include <filesystem>
#include <fstream>
#include <set>

#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include "fixtures.hpp"
#include <mneu/core/atomic_file.hpp>

namespace test_cli_batch {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

fs::path fresh(const std::string& name) { return test_fixtures::fresh_dir("cli_batch", name); }

// A 12^3 sphere SDF: `mneu extract --grid` on it takes milliseconds.

json read_json(const fs::path& p) { return json::parse(mneu::read_file(p.string())); }

std::string ok_job(const std::string& id, const std::string& npy) {
  return json{{"id", id}, {"argv", {"extract", "--grid", npy, "-o", "mesh.ply", "-q"}}}.dump();
}

}  // namespace

TEST_CASE("mneu batch --shard i/n partitions the jobs: every job in exactly one shard, j % n == i") {
  const fs::path d = fresh("shard");
  const std::string npy = test_fixtures::sphere_npy(d);
  const int n_jobs = 7, n = 3;
  {
    std::ofstream m(d / "m.jsonl");
    for (int j = 0; j < n_jobs; ++j) m << ok_job("e" + std::to_string(j), npy) << "\n";
  }
  std::multiset<std::string> seen;
  for (int i = 0; i < n; ++i) {
    auto r = run_cli("batch " + (d / "m.jsonl").string() + " -o " + (d / "out").string() + " --shard " + std::to_string(i) + "/" +
                     std::to_string(n));
    CHECK(r.status == 0);
    const json s = read_json(d / "out" / ("summary-" + std::to_string(i) + "-of-3.json"));
    for (const auto& jb : s["jobs"]) {
      CHECK(jb["index"].get<int>() % n == i);
      CHECK(jb["status"] == "done");
      seen.insert(jb["id"].get<std::string>());
    }
  }
  CHECK(seen.size() == std::size_t(n_jobs));  // union = all, each once (disjoint)
  for (int j = 0; j < n_jobs; ++j) {
    CHECK(seen.count("e" + std::to_string(j)) == 1);
    const fs::path jd = d / "out" / ("e" + std::to_string(j));
    CHECK(fs::exists(jd / "mesh.ply"));  // relative -o lands in the job's directory
    CHECK(fs::exists(jd / "config.json"));
    CHECK(fs::exists(jd / "log.txt"));
    CHECK(read_json(jd / "status.json")["status"] == "done");
  }
  // A bad shard is bad usage.
  CHECK(run_cli("batch " + (d / "m.jsonl").string() + " -o " + (d / "out").string() + " --shard 3/3").status == 2);
  CHECK(run_cli("batch " + (d / "m.jsonl").string() + " -o " + (d / "out").string() + " --shard x").status == 2);
}

TEST_CASE("mneu batch: a failing job does not stop the others, and a re-run skips the jobs already done") {
  const fs::path d = fresh("fail");
  const std::string npy = test_fixtures::sphere_npy(d);
  {
    std::ofstream m(d / "m.jsonl");
    m << ok_job("first", npy) << "\n";
    m << json{{"id", "broken"}, {"argv", {"extract", "--grid", (d / "missing.npy").string(), "-o", "x.ply"}}}.dump() << "\n";
    m << "\n";  // blank lines are not jobs
    m << json{{"id", "third"}, {"cmd", "extract"}, {"args", {{"grid", npy}, {"output", "m.ply"}, {"res", 12}}}}.dump() << "\n";
  }
  const std::string cmd = "batch " + (d / "m.jsonl").string() + " -o " + (d / "out").string();
  auto r = run_cli(cmd);
  CHECK(r.status == 1);
  const json s = read_json(d / "out" / "summary.json");
  REQUIRE(s["jobs"].size() == 3);
  CHECK(s["jobs"][0]["status"] == "done");
  CHECK(s["jobs"][1]["status"] == "failed");
  CHECK(s["jobs"][1]["exit_code"] == 1);
  CHECK(s["jobs"][2]["status"] == "done");
  CHECK(s["failed"] == 1);
  CHECK(fs::exists(d / "out" / "third" / "m.ply"));
  CHECK(read_json(d / "out" / "broken" / "status.json")["status"] == "failed");
  CHECK(mneu::read_file((d / "out" / "broken" / "log.txt").string()).find("missing.npy") != std::string::npos);
  // Re-run: the done jobs are skipped (their outputs untouched), the failed one runs again.
  const auto t_first = fs::last_write_time(d / "out" / "first" / "mesh.ply");
  auto r2 = run_cli(cmd);
  CHECK(r2.status == 1);
  const json s2 = read_json(d / "out" / "summary.json");
  CHECK(s2["jobs"][0]["status"] == "skipped");
  CHECK(s2["jobs"][1]["status"] == "failed");
  CHECK(s2["jobs"][2]["status"] == "skipped");
  CHECK(s2["skipped"] == 2);
  CHECK(fs::last_write_time(d / "out" / "first" / "mesh.ply") == t_first);
}

TEST_CASE("mneu batch: a malformed manifest line is an error naming the line, and nothing runs") {
  const fs::path d = fresh("bad");
  const std::string npy = test_fixtures::sphere_npy(d);
  auto write = [&](const std::vector<std::string>& lines) {
    std::ofstream m(d / "m.jsonl");
    for (const auto& l : lines) m << l << "\n";
  };
  const std::string cmd = "batch " + (d / "m.jsonl").string() + " -o " + (d / "out").string();
  write({ok_job("a", npy), ok_job("b", npy), "{\"id\": \"c\", \"argv\": [\"extract\""});
  auto r = run_cli(cmd);
  CHECK(r.status == 1);
  CHECK(r.out.find("line 3") != std::string::npos);
  CHECK(!fs::exists(d / "out" / "a"));  // the whole manifest is checked before any job runs
  write({ok_job("a", npy), ok_job("a", npy)});
  r = run_cli(cmd);
  CHECK(r.status == 1);
  CHECK(r.out.find("line 2") != std::string::npos);
  CHECK(r.out.find("earlier line") != std::string::npos);
  write({"{\"id\": \"x\", \"argv\": [\"no-such-command\"]}"});
  r = run_cli(cmd);
  CHECK(r.status == 1);
  CHECK(r.out.find("not a mneu subcommand") != std::string::npos);
  write({"{\"id\": \"../up\", \"argv\": [\"extract\"]}"});
  CHECK(run_cli(cmd).status == 1);
  write({"{\"id\": \"x\", \"argv\": [\"extract\"], \"cmd\": \"extract\"}"});
  CHECK(run_cli(cmd).status == 1);
  write({ok_job("a", npy), "{\"id\": \"y\", \"n\": 1e400}"});  // too large for a double: not a crash
  r = run_cli(cmd);
  CHECK(r.status == 1);
  CHECK(r.out.find("line 2") != std::string::npos);
  CHECK(r.out.find("not valid JSON") != std::string::npos);
  CHECK(!fs::exists(d / "out" / "a"));
}

TEST_CASE("mneu batch reads an edit job's metrics back: its result in one line in the summary") {
  const fs::path d = fresh("edit");
  const std::string model = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";
  const std::string src = (d / "src.ply").string();
  REQUIRE(run_cli("-q extract " + model + " -o " + src + " --res 16").status == 0);
  {
    std::ofstream m(d / "m.jsonl");
    m << json{{"id", "e"}, {"cmd", "edit"},
              {"args", {{"model", model}, {"source", src}, {"target", src}, {"output", "edited.safetensors"},
                        {"octree-depths", json::array({4})}, {"iters-per-depth", 2}, {"metrics", "m.json"}, {"metrics-views", 1}, {"metrics-size", 8}}}}
             .dump()
      << "\n";
  }
  auto r = run_cli("batch " + (d / "m.jsonl").string() + " -o " + (d / "out").string());
  CAPTURE(r.out);
  REQUIRE(r.status == 0);
  REQUIRE(fs::exists(d / "out" / "e" / "m.json"));
  const json s = read_json(d / "out" / "summary.json");
  REQUIRE(s["jobs"].size() == 1);
  const std::string result = s["jobs"][0].value("result", "");
  CHECK(result.find("surface Chamfer") != std::string::npos);
  CHECK(result.find("preservation") != std::string::npos);
  CHECK(r.out.find(result) != std::string::npos);
}

}  // namespace test_cli_batch
