// mneu batch: run the jobs of a JSON-lines manifest, each in a child process with its own run directory.
//
// Manifest: one job per non-blank line, a JSON object with
//   "id"    optional: the job's directory name ([A-Za-z0-9._-], unique; default "job<j>");
//   either "argv": ["extract", "model.pth", "-o", "mesh.ply", "--res", "64"]  (the words after `mneu`)
//   or     "cmd": "edit", "args": {"model": "m.safetensors", "target": "t.ply", "iters": 50}
//          (args is a config file for the command: tools/cli/config.hpp; written to DIR/<id>/args.json).
// j is the job's 0-based index among the non-blank lines. The whole manifest is checked before any job
// runs: a malformed line is Error(manifest, "line L", ...) and nothing runs (a typo found after hours of
// jobs, or shards that disagree on j, would be worse).
//
// Each job runs as `mneu --run-dir DIR/<id> [--threads/--seed/--quiet of the batch] <argv>` in a child
// process (so a crash or exit() in a job cannot take the batch down): relative output paths land in
// DIR/<id>/, which also gets config.json and log.txt; relative input paths are taken from the working
// directory of `mneu batch`. DIR/<id>/status.json records {"status": "running" | "done" | "failed",
// "exit_code", "signal", "seconds", "argv"}. A job whose status says done is skipped; a job that failed
// or was interrupted is run again from an emptied DIR/<id>/.
// --shard i/n takes the jobs with j % n == i (0 <= i < n), so `mneu batch m.jsonl --shard $SLURM_ARRAY_TASK_ID/N`
// or `parallel mneu batch m.jsonl --shard {}/4 ::: 0 1 2 3` spreads a manifest; shards may share DIR.
// An edit job that wrote --metrics gets its result in one line in the summary ("result").
// The summary is printed and written to DIR/summary.json (DIR/summary-<i>-of-<n>.json with --shard);
// exit status 0 when every job of the shard is done, 1 when one failed.
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>

#include <nlohmann/json.hpp>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/optim/edit.hpp>
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"

namespace mneu::cli {
namespace batch_cmd {  // named: the CLI is a unity build

namespace fs = std::filesystem;
using nlohmann::json;

struct Opts {
  std::string manifest, out = "batch-out", shard = "0/1";
};

struct Job {
  std::size_t index = 0;
  int line = 0;
  std::string id;
  std::vector<std::string> argv;  // words after `mneu` (cmd form: the command's words)
  bool has_args = false;
  json args;
};

bool valid_id(const std::string& id) {
  if (id.empty() || id == "." || id == ".." || id.size() > 200) return false;
  for (char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-')) return false;
  return true;
}

std::vector<Job> read_manifest(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw Error(path, "", "cannot open the manifest");
  std::set<std::string> names;
  for (const auto& c : registry()) names.insert(c.name);
  std::vector<Job> jobs;
  std::set<std::string> ids;
  std::string text;
  int line = 0;
  while (std::getline(in, text)) {
    ++line;
    if (text.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = "line " + std::to_string(line);
    json j;
    try {
      j = json::parse(text);
    } catch (const json::exception& e) {  // parse errors, and numbers too large for a double
      throw Error(path, where, std::string("is not valid JSON: ") + e.what());
    }
    if (!j.is_object()) throw Error(path, where, "expected a JSON object {\"id\": ..., \"argv\": [...]} or {\"cmd\": ..., \"args\": {...}}");
    Job job;
    job.index = jobs.size();
    job.line = line;
    for (const auto& [k, v] : j.items())
      if (k != "id" && k != "argv" && k != "cmd" && k != "args")
        throw Error(path, where, "unknown key '" + k + "' (expected id, argv, or cmd and args)");
    if (j.contains("id")) {
      if (!j["id"].is_string()) throw Error(path, where, "\"id\" must be a string");
      job.id = j["id"].get<std::string>();
    } else {
      job.id = "job" + std::to_string(job.index);
    }
    if (!valid_id(job.id)) throw Error(path, where, "id '" + job.id + "' is not a directory name of letters, digits, '.', '_' or '-'");
    if (!ids.insert(job.id).second) throw Error(path, where, "id '" + job.id + "' is used by an earlier line");
    const bool has_argv = j.contains("argv"), has_cmd = j.contains("cmd");
    if (has_argv == has_cmd) throw Error(path, where, "give either \"argv\" or \"cmd\" (with \"args\"), not both or neither");
    if (has_argv) {
      if (j.contains("args")) throw Error(path, where, "\"args\" goes with \"cmd\", not with \"argv\"");
      if (!j["argv"].is_array() || j["argv"].empty()) throw Error(path, where, "\"argv\" must be a non-empty array of strings");
      for (const auto& a : j["argv"]) {
        if (!a.is_string()) throw Error(path, where, "\"argv\" must hold only strings");
        job.argv.push_back(a.get<std::string>());
      }
    } else {
      if (!j["cmd"].is_string()) throw Error(path, where, "\"cmd\" must be a string (a subcommand)");
      std::string c = j["cmd"].get<std::string>();
      for (std::size_t p = 0; p < c.size();) {  // "bench mlp" -> two words
        const std::size_t q = c.find(' ', p);
        const std::string w = c.substr(p, q == std::string::npos ? std::string::npos : q - p);
        if (!w.empty()) job.argv.push_back(w);
        if (q == std::string::npos) break;
        p = q + 1;
      }
      if (job.argv.empty()) throw Error(path, where, "\"cmd\" is empty");
      if (j.contains("args")) {
        if (!j["args"].is_object()) throw Error(path, where, "\"args\" must be an object of options ({\"iters\": 50})");
        job.has_args = true;
        job.args = j["args"];
      }
    }
    const std::string& c = job.argv.front();
    if (c == "batch") throw Error(path, where, "a batch job cannot run `mneu batch`");
    if (!names.count(c)) throw Error(path, where, "'" + c + "' is not a mneu subcommand");
    jobs.push_back(std::move(job));
  }
  return jobs;
}

void parse_shard(const std::string& s, long& i, long& n) {
  const auto slash = s.find('/');
  try {
    if (slash == std::string::npos) throw std::invalid_argument(s);
    std::size_t p1 = 0, p2 = 0;
    i = std::stol(s.substr(0, slash), &p1);
    n = std::stol(s.substr(slash + 1), &p2);
    if (p1 != slash || p2 != s.size() - slash - 1) throw std::invalid_argument(s);
  } catch (const std::exception&) {
    throw UsageError("--shard: '" + s + "' is not i/n (two integers, e.g. 0/4)");
  }
  if (n < 1 || i < 0 || i >= n) throw UsageError("--shard: '" + s + "' needs n >= 1 and 0 <= i < n");
}

std::string self_exe() {
  std::error_code ec;
  const fs::path p = fs::read_symlink("/proc/self/exe", ec);
  if (ec) throw Error("/proc/self/exe", "", "cannot find the mneu executable to run jobs with");
  return p.string();
}

bool has_word(const std::vector<std::string>& v, const std::string& w) {
  for (const auto& s : v)
    if (s == w || s.rfind(w + "=", 0) == 0) return true;
  return false;
}

// The metrics file an edit job writes (its --metrics, relative to the job's run directory), or "".
std::string edit_metrics_path(const Job& job, const fs::path& dir) {
  if (job.argv.front() != "edit") return "";
  std::string m;
  for (std::size_t k = 1; k < job.argv.size(); ++k) {
    const std::string& a = job.argv[k];
    if (a == "--metrics" && k + 1 < job.argv.size()) m = job.argv[k + 1];
    if (a.rfind("--metrics=", 0) == 0) m = a.substr(10);
  }
  if (m.empty() && job.has_args && job.args.contains("metrics") && job.args["metrics"].is_string())
    m = job.args["metrics"].get<std::string>();
  if (m.empty()) return "";
  return fs::path(m).is_absolute() ? m : (dir / m).string();
}

// An edit job's result in one line, read back from its metrics (optim/edit.hpp's schema).
void add_edit_result(const Job& job, const fs::path& dir, json& rec) {
  const std::string m = edit_metrics_path(job, dir);
  if (m.empty() || !fs::exists(m)) return;
  try {
    const json r = json::parse(read_file(m));
    rec["result"] = optim::edit_summary_line(r);
    std::printf("[%zu] %s: %s\n", job.index, job.id.c_str(), rec["result"].get<std::string>().c_str());
  } catch (const std::exception&) {
  }
}

// Runs argv as a child process; returns the wait status.
int run_child(const std::string& exe, const std::vector<std::string>& argv) {
  std::vector<char*> cargv;
  for (const auto& a : argv) cargv.push_back(const_cast<char*>(a.c_str()));
  cargv.push_back(nullptr);
  std::fflush(stdout);
  std::fflush(stderr);
  const pid_t pid = fork();
  if (pid < 0) throw Error(std::string("fork: ") + std::strerror(errno));
  if (pid == 0) {
    execv(exe.c_str(), cargv.data());
    std::fprintf(stderr, "mneu batch: cannot run %s: %s\n", exe.c_str(), std::strerror(errno));
    _exit(127);
  }
  int st = 0;
  while (waitpid(pid, &st, 0) < 0)
    if (errno != EINTR) throw Error(std::string("waitpid: ") + std::strerror(errno));
  return st;
}

int run(const Opts& o, const Globals& g) {
  long si = 0, sn = 1;
  parse_shard(o.shard, si, sn);
  Outputs outs({o.manifest}, false);  // the folder is reused by a re-run (done jobs are skipped)
  outs.folder(o.out);
  const std::vector<Job> jobs = read_manifest(o.manifest);
  const std::string exe = self_exe();
  std::error_code ec;
  outs.create_folders();
  json summary{{"manifest", o.manifest}, {"shard", o.shard}, {"jobs", json::array()}};
  long n_done = 0, n_failed = 0, n_skipped = 0;
  std::printf("batch %s: %zu jobs, shard %ld/%ld\n", o.manifest.c_str(), jobs.size(), si, sn);
  for (const Job& job : jobs) {
    if (long(job.index % std::size_t(sn)) != si) continue;
    const fs::path dir = fs::path(o.out) / job.id;
    const fs::path status = dir / "status.json";
    json rec{{"id", job.id}, {"index", job.index}, {"line", job.line}};
    if (fs::exists(status)) {
      json prev;
      try {
        prev = json::parse(read_file(status.string()));
      } catch (const std::exception&) {
      }
      if (prev.is_object() && prev.value("status", "") == "done") {
        rec["status"] = "skipped";
        rec["reason"] = "done in an earlier run";
        ++n_skipped;
        std::printf("[%zu] %s: skipped (done before)\n", job.index, job.id.c_str());
        summary["jobs"].push_back(rec);
        continue;
      }
      fs::remove_all(dir, ec);  // an earlier failed or interrupted attempt: start over
    } else if (fs::exists(dir)) {
      rec["status"] = "failed";
      rec["reason"] = dir.string() + " exists and was not made by mneu batch (no status.json); not touched";
      ++n_failed;
      std::printf("[%zu] %s: FAILED (%s)\n", job.index, job.id.c_str(), rec["reason"].get<std::string>().c_str());
      summary["jobs"].push_back(rec);
      continue;
    }
    fs::create_directories(dir, ec);
    std::vector<std::string> argv{exe, "--run-dir", dir.string()};
    if (!has_word(job.argv, "--threads")) argv.insert(argv.end(), {"--threads", std::to_string(g.threads)});
    if (!has_word(job.argv, "--seed")) argv.insert(argv.end(), {"--seed", std::to_string(g.seed)});
    if (g.quiet && !has_word(job.argv, "--quiet") && !has_word(job.argv, "-q")) argv.push_back("--quiet");
    if (job.has_args) {
      const fs::path args = dir / "args.json";
      write_file_atomic(args.string(), job.args.dump(2) + "\n");
      argv.insert(argv.end(), {"--config", args.string()});
    }
    argv.insert(argv.end(), job.argv.begin(), job.argv.end());
    const std::vector<std::string> shown(argv.begin() + 1, argv.end());
    write_file_atomic(status.string(), json{{"id", job.id}, {"status", "running"}, {"argv", shown}}.dump(2) + "\n");
    std::printf("[%zu] %s: mneu", job.index, job.id.c_str());
    for (const auto& a : shown) std::printf(" %s", a.c_str());
    std::printf("\n");
    const auto t0 = std::chrono::steady_clock::now();
    const int st = run_child(exe, argv);
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    json js{{"id", job.id}, {"index", job.index}, {"argv", shown}, {"seconds", secs}, {"exit_code", nullptr}, {"signal", nullptr}};
    bool ok = false;
    if (WIFEXITED(st)) {
      js["exit_code"] = WEXITSTATUS(st);
      ok = WEXITSTATUS(st) == 0;
    } else if (WIFSIGNALED(st)) {
      js["signal"] = WTERMSIG(st);
    }
    js["status"] = ok ? "done" : "failed";
    write_file_atomic(status.string(), js.dump(2) + "\n");
    rec["status"] = js["status"];
    rec["exit_code"] = js["exit_code"];
    rec["signal"] = js["signal"];
    rec["seconds"] = secs;
    (ok ? n_done : n_failed) += 1;
    std::printf("[%zu] %s: %s (%s, %.1fs)\n", job.index, job.id.c_str(), ok ? "done" : "FAILED",
                WIFEXITED(st) ? ("exit " + std::to_string(WEXITSTATUS(st))).c_str()
                              : ("signal " + std::to_string(WIFSIGNALED(st) ? WTERMSIG(st) : 0)).c_str(),
                secs);
    if (ok) add_edit_result(job, dir, rec);
    summary["jobs"].push_back(rec);
  }
  summary["done"] = n_done;
  summary["failed"] = n_failed;
  summary["skipped"] = n_skipped;
  const fs::path sp = fs::path(o.out) / (sn == 1 ? std::string("summary.json")
                                                  : "summary-" + std::to_string(si) + "-of-" + std::to_string(sn) + ".json");
  write_file_atomic(sp.string(), summary.dump(2) + "\n");
  std::printf("summary: %ld done, %ld failed, %ld skipped (done before); %s\n", n_done, n_failed, n_skipped, sp.string().c_str());
  return n_failed > 0 ? 1 : 0;
}

Register reg("batch", "run the jobs of a JSON-lines manifest, one child process and output directory per job",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               opt(sub, "manifest", o->manifest, "one job per line: {\"id\", \"argv\": [...]} or {\"id\", \"cmd\", "
                   "\"args\": {...}}").required();
               opt(sub, "-o,--output", o->out, "folder of the job folders (DIR/<id>/) and the summary");
               opt(sub, "--shard", o->shard, "i/n: run the jobs j with j % n == i (j: 0-based line index of the job)");
               examples(sub, {"mneu batch jobs.jsonl -o runs/",
                              "mneu batch jobs.jsonl -o runs/ --shard $SLURM_ARRAY_TASK_ID/8"});
               return [o, &g] { return run(*o, g); };
             });

}  // namespace batch_cmd
}  // namespace mneu::cli
