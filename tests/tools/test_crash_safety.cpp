// tests/tools/test_crash_safety.cpp: `mneu train` killed with SIGKILL at random moments, mostly while it
// writes its checkpoint (every iteration), never leaves a broken file: the model file and its .adam
// state are each absent, or old, or complete and valid. A run killed (or stopped with --stop-after)
// and continued with --resume ends byte-identical to an uninterrupted run.
#include <doctest/doctest.h>

#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <random>
#include <thread>

#include "cli_util.hpp"
#include <mneu/core/atomic_file.hpp>
#include <mneu/core/safetensors.hpp>
#include <mneu/field/model.hpp>

namespace test_crash_safety {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;

namespace {

// Tiny training: 8 x 8 images, 2 views, 16 rays of 4 + 4 samples, a checkpoint after every iteration.
const std::string kTrain =
    "--threads 1 -q train builtin --iters {iters} --rays 16 --samples 4 --importance 4 --scene-views 2 --scene-size 8 "
    "--checkpoint-every 1";

std::string train_args(const std::string& out, long iters, bool resume) {
  std::string a = kTrain;
  a.replace(a.find("{iters}"), 7, std::to_string(iters));
  return a + " -o " + out + (resume ? " --resume" : "");
}

// Starts mneu with `args` (split on spaces), output discarded.
pid_t spawn(const std::string& args) {
  std::vector<std::string> parts{MNEU_CLI};
  for (std::size_t p = 0, q; p < args.size(); p = q + 1) {
    q = args.find(' ', p);
    if (q == std::string::npos) q = args.size();
    if (q > p) parts.push_back(args.substr(p, q - p));
  }
  const pid_t pid = fork();
  if (pid == 0) {
    std::vector<char*> argv;
    for (auto& s : parts) argv.push_back(s.data());
    argv.push_back(nullptr);
    if (!freopen("/dev/null", "w", stdout) || !freopen("/dev/null", "w", stderr)) _exit(126);
    execv(argv[0], argv.data());
    _exit(127);
  }
  return pid;
}

// Exit status, or -signal when killed.
int wait_for(pid_t pid) {
  int st = 0;
  waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : WIFSIGNALED(st) ? -WTERMSIG(st) : -1000;
}

bool exited(pid_t pid, int& status) {
  int st = 0;
  if (waitpid(pid, &st, WNOHANG) != pid) return false;
  status = WIFEXITED(st) ? WEXITSTATUS(st) : -1000;
  return true;
}

// Temporary files a killed writer left beside the target (<path>.tmp-<pid>-<n>).
int remove_temporaries(const fs::path& dir) {
  int n = 0;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string().find(".tmp-") != std::string::npos) {
      fs::remove(e.path());
      ++n;
    }
  return n;
}

// The files a kill may leave: each absent or complete and valid.
void check_checkpoint(const std::string& model) {
  if (fs::exists(model)) {
    CHECK_NOTHROW((void)load_model(model));
  }
  if (fs::exists(model + ".adam")) {
    SafeTensors st;
    CHECK_NOTHROW(st = read_safetensors(model + ".adam"));
    CHECK(st.metadata.count("iter") == 1);
  }
}


// Runs (and resumes) training, killing it `kills` times at random moments after its first checkpoint,
// then (with `finish`) lets the last resume finish. Returns how many kills interrupted a write (left a
// temporary file).
int train_with_kills(const std::string& model, long iters, int kills, std::mt19937& rng, bool finish = true) {
  int mid_write = 0;
  const fs::path dir = fs::path(model).parent_path();
  for (int k = 0; k <= kills; ++k) {
    if (k == kills && !finish) break;
    const bool resume = fs::exists(model + ".adam");
    const pid_t pid = spawn(train_args(model, iters, resume));
    if (k == kills) {
      REQUIRE(wait_for(pid) == 0);
      break;
    }
    // Wait for two checkpoints newer than the one resumed from, timing the interval between them
    // (a build under ASan checkpoints far less often than a Release one), then kill at a random moment
    // in the last quarter of the next interval, where its write happens (the write ends the interval:
    // model file, then the .adam whose new mtime the wait sees).
    int status = 0;
    bool done = false;
    auto next_checkpoint = [&]() {
      struct stat st0 {};
      const bool had = stat((model + ".adam").c_str(), &st0) == 0;
      for (int i = 0; i < 200000 && !done; ++i) {
        struct stat st {};
        if (stat((model + ".adam").c_str(), &st) == 0 &&
            (!had || st.st_mtim.tv_sec != st0.st_mtim.tv_sec || st.st_mtim.tv_nsec != st0.st_mtim.tv_nsec))
          return;
        done = exited(pid, status);
        std::this_thread::sleep_for(std::chrono::microseconds(200));
      }
    };
    next_checkpoint();
    const auto t1 = std::chrono::steady_clock::now();
    next_checkpoint();
    REQUIRE_MESSAGE(!done, "training finished before it could be killed; raise --iters");
    const auto interval = std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - t1);
    const long us = std::max<long>(1000, long(interval.count()));
    std::this_thread::sleep_for(std::chrono::microseconds(std::uniform_int_distribution<long>(us * 3 / 4, us)(rng)));
    kill(pid, SIGKILL);
    const int r = wait_for(pid);
    if (r != -SIGKILL) {  // it finished on its own just before the signal
      REQUIRE(r == 0);
      break;
    }
    check_checkpoint(model);
    mid_write += remove_temporaries(dir) > 0;
  }
  return mid_write;
}

}  // namespace

TEST_CASE("crash safety: SIGKILL during checkpoint writes leaves the old or the complete new file") {
  const Scratch s("crash_kill");
  const std::string model = (s.dir / "m.safetensors").string();
  std::mt19937 rng(20240607);
  // A run far too long to finish: only the kills matter here (each checked by check_checkpoint).
  int mid_write = train_with_kills(model, 100000, 16, rng, /*finish=*/false), kills = 16;
  // Where writes are a small share of the time (under ASan), go on until one is hit (at most 48 more).
  for (; mid_write == 0 && kills < 64; kills += 16) mid_write += train_with_kills(model, 100000, 16, rng, false);
  MESSAGE("kills that interrupted a write: " << mid_write << " of " << kills);
  CHECK(mid_write >= 1);  // the test must actually hit the write window
}

TEST_CASE("crash safety: killed and resumed training ends byte-identical to an uninterrupted run") {
  const Scratch s("crash_resume");
  const long iters = 30;
  const std::string ref = (s.dir / "ref.safetensors").string();
  REQUIRE(run_cli(train_args(ref, iters, false)).status == 0);

  SUBCASE("SIGKILL at random moments, then --resume") {
    const std::string model = (s.dir / "killed.safetensors").string();
    std::mt19937 rng(7);
    train_with_kills(model, iters, 3, rng);
    CHECK(read_file(model) == read_file(ref));
    CHECK(read_file(model + ".adam") == read_file(ref + ".adam"));
  }
  SUBCASE("--stop-after, then --resume") {
    const std::string model = (s.dir / "stopped.safetensors").string();
    const CliResult a = run_cli(train_args(model, iters, false) + " --stop-after 11");
    INFO(a.out);
    REQUIRE(a.status == 0);
    CHECK(read_file(model) != read_file(ref));  // half-way differs (else the comparison proves nothing)
    const CliResult b = run_cli(train_args(model, iters, true));
    INFO(b.out);
    REQUIRE(b.status == 0);
    CHECK(read_file(model) == read_file(ref));
    CHECK(read_file(model + ".adam") == read_file(ref + ".adam"));
  }
}

}  // namespace test_crash_safety
