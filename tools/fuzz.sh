#!/usr/bin/env bash
# Builds the libFuzzer targets (clang, ASan + UBSan, coverage) into build-san/ and runs each for a
# bounded time: tools/fuzz.sh [seconds per target, default 20] [target ...] (default: every target).
# Each target first replays its seed corpus (tests/fuzz/corpus/<name>) and the saved regressions
# (tests/data/regress/<name>, when present), then mutates for the given time in a scratch copy of the
# corpus (build-san/corpus/<name>, so the repository's seeds stay small). A crash, sanitizer report,
# hang (>10 s per input), leak or allocation over 1 GiB fails the script; libFuzzer leaves the input
# in build-san/artifacts/ (turn it into a regression: tests/data/regress/README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-20}"
shift || true
bash tools/setup.sh
source tools/san_config.sh
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  for f in tests/fuzz/fuzz_*.cpp; do n="$(basename "$f" .cpp)"; targets+=("${n#fuzz_}"); done
fi
cmake --build build-san -j"$(nproc)" --target "${targets[@]/#/fuzz_}"
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:symbolize=1:allocator_may_return_null=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
export LSAN_OPTIONS="suppressions=$PWD/tools/lsan.supp:print_suppressions=0"
mkdir -p build-san/artifacts
status=0
for t in "${targets[@]}"; do
  bin="build-san/bin/fuzz_$t"
  seeds="tests/fuzz/corpus/$t"
  work="build-san/corpus/$t"
  mkdir -p "$work"
  replay=("$seeds"/*)
  [ -d "tests/data/regress/$t" ] && replay+=(tests/data/regress/"$t"/*)
  echo "== fuzz_$t: replaying ${#replay[@]} seeds and regressions"
  if ! "$bin" -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 "${replay[@]}" > "build-san/fuzz_$t.replay.log" 2>&1; then
    echo "fuzz_$t: a seed or regression fails (build-san/fuzz_$t.replay.log)"; tail -30 "build-san/fuzz_$t.replay.log"
    status=1; continue
  fi
  echo "== fuzz_$t: ${secs} s"
  if ! "$bin" -max_total_time="$secs" -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 -max_len=65536 \
       -print_final_stats=1 -artifact_prefix="build-san/artifacts/$t-" "$work" "$seeds" > "build-san/fuzz_$t.log" 2>&1; then
    echo "fuzz_$t: FOUND A FAILURE (build-san/fuzz_$t.log, inputs in build-san/artifacts/)"; tail -40 "build-san/fuzz_$t.log"
    status=1
  else
    grep -E "^stat::number_of_executed_units|^Done" "build-san/fuzz_$t.log" | tr '\n' ' '; echo
  fi
done
rm -rf /tmp/mneu_fuzz_*
exit $status
