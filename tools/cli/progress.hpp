#pragma once
// tools/cli/progress.hpp: one updating line per stage on a terminal; plain periodic lines otherwise;
// nothing with --quiet.
#include <cstdint>
#include <cstdio>
#include <functional>
#include <memory>
#include <string>
#include <unistd.h>

#include <mneu/core/sysinfo.hpp>

namespace mneu::cli {

// Whether stderr is a terminal. main() records it before --run-dir redirects stderr into a pipe (the log
// tee), so progress keeps updating one line on the terminal (the log keeps only the final lines).
inline int& stderr_tty_state() {
  static int s = -1;  // -1: ask isatty
  return s;
}
inline bool stderr_is_tty() { return stderr_tty_state() < 0 ? isatty(fileno(stderr)) != 0 : stderr_tty_state() != 0; }

// One line per stage: "stage done/total detail rate/s eta T". On a terminal the line updates in place
// (at most 5 times a second); otherwise a plain line every 10 s and at the end; nothing with --quiet.
// Any long step can use it:
//   Progress pr("evaluate", nodes, g.quiet);
//   for (...) pr.update(done, "chamfer 1.2e-3");   // cheap: prints only when due
//   pr.done("(123 of 456 nodes evaluated)");         // "evaluate done in 12s (...)"; or pr.clear()
// render_view (render_util.hpp) reports a view's rays to one.
class Progress {
 public:
  Progress(std::string stage, long total, bool quiet)
      : stage_(std::move(stage)), total_(total), quiet_(quiet), tty_(stderr_is_tty()), t0_(now_seconds()) {}
  // Reports item `done` of total with a free-form detail ("loss 0.12 psnr 24.1").
  // The rate and ETA count from the first update on, so what came before it (setup, a cache built in
  // the first item, earlier stages) does not stretch the estimate; the first line has neither.
  void update(long done, const std::string& detail) {
    if (quiet_) return;
    const double now = now_seconds();
    if (first_t_ < 0) {
      first_t_ = now;
      first_done_ = done;
    } else if (tty_ ? now - last_ < 0.2 && done < total_ : now - last_ < 10.0 && done < total_) {
      return;
    }
    last_ = now;
    const double el = now - first_t_;
    const double rate = el > 0 && done > first_done_ ? double(done - first_done_) / el : 0;
    char buf[512];
    if (rate > 0)
      std::snprintf(buf, sizeof buf, "%s %ld/%ld %s %.2f/s eta %s", stage_.c_str(), done, total_, detail.c_str(), rate,
                    fmt_time(double(total_ - done) / rate).c_str());
    else
      std::snprintf(buf, sizeof buf, "%s %ld/%ld %s", stage_.c_str(), done, total_, detail.c_str());
    if (tty_)
      std::fprintf(stderr, "\r\033[K%s", buf);
    else
      std::fprintf(stderr, "%s\n", buf);
    std::fflush(stderr);
  }
  // Removes the terminal line and prints nothing (the caller prints its own summary).
  void clear() {
    if (!quiet_ && tty_) std::fprintf(stderr, "\r\033[K");
  }
  // A line of its own between updates (a warning or a note: printed also with --quiet).
  static void note(const std::string& line) {
    std::fprintf(stderr, "%smneu: %s\n", stderr_is_tty() ? "\r\033[K" : "", line.c_str());
    std::fflush(stderr);
  }
  // The stage begins now (for a line made before an earlier stage ran): "done in" counts from here.
  void start() {
    t0_ = now_seconds();
    first_t_ = -1;
    last_ = -1e9;
  }
  void done(const std::string& detail = "") {
    if (quiet_) return;
    if (tty_) std::fprintf(stderr, "\r\033[K");
    std::fprintf(stderr, "%s done in %s %s\n", stage_.c_str(), fmt_time(now_seconds() - t0_).c_str(), detail.c_str());
  }
  static std::string fmt_time(double s) {
    char b[32];
    if (s < 60) std::snprintf(b, sizeof b, "%.0fs", s);
    else if (s < 3600) std::snprintf(b, sizeof b, "%dm%02ds", int(s) / 60, int(s) % 60);
    else std::snprintf(b, sizeof b, "%dh%02dm", int(s) / 3600, (int(s) / 60) % 60);
    return b;
  }

 private:
  std::string stage_;
  long total_;
  bool quiet_, tty_;
  double t0_, last_ = -1e9;
  double first_t_ = -1;  // time of the first update (-1: none yet)
  long first_done_ = 0;
};

// An edit's two lines (optim::EditCallbacks::stage reports "match", "geometry", "colour" as each ends):
// each line starts when its stage begins and is done when the stage ends.
inline void edit_stage_lines(const std::string& stage, Progress& geometry, Progress& colour) {
  if (stage == "match") {
    geometry.start();
    colour.start();
  }
  if (stage == "geometry") {
    geometry.done();
    colour.start();
  }
  if (stage == "colour") colour.done();
}

// A progress line for a library call that reports (done, total) as it goes (RenderOptions::progress):
// the line starts at the first report, when the total is known. Keep the returned function's owner
// alive for the call; call finish() after it for the final line.
class CountProgress {
 public:
  CountProgress(std::string stage, std::string unit, bool quiet)
      : stage_(std::move(stage)), unit_(std::move(unit)), quiet_(quiet), t0_(now_seconds()) {}
  std::function<void(std::int64_t, std::int64_t)> callback() {
    return [this](std::int64_t done, std::int64_t total) {
      if (!line_) line_ = std::make_unique<Progress>(stage_, long(total), quiet_);
      line_->update(long(done), unit_);
    };
  }
  void finish(const std::string& detail = "") {
    if (line_) line_->done(detail);
    else if (!quiet_) std::fprintf(stderr, "%s done in %s %s\n", stage_.c_str(), Progress::fmt_time(now_seconds() - t0_).c_str(), detail.c_str());
  }
  // Removes the terminal line and prints nothing (the caller prints its own summary).
  void clear() {
    if (line_) line_->clear();
  }

 private:
  std::string stage_, unit_;
  bool quiet_;
  double t0_;
  std::unique_ptr<Progress> line_;
};

}  // namespace mneu::cli
