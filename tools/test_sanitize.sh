#!/usr/bin/env bash
# The library test suites under AddressSanitizer + UndefinedBehaviorSanitizer (CI runs it after
# tools/test.sh): a separate clang build in build-san/ (MNEU_SANITIZE and MNEU_FUZZ: -O1, every report
# fatal, plus libFuzzer's coverage instrumentation so that tools/fuzz.sh reuses the same build), then
# ctest. LeakSanitizer is on, with one suppression (tools/lsan.supp): TBB's own observer bookkeeping.
# By default (CI) all seven suites run: core (every core reader: npy/npz, zip, pickle, .pth,
# safetensors, PNG, EXR; threading), autodiff (the tape, the fused network), field (networks, renderer,
# datasets, model files), mesh, octree, optim and tools (the CLI suite, which runs the instrumented mneu
# as child processes), less the long cases listed in tools/san_exclude.txt (passed to the suites as
# MNEU_TEST_EXCLUDE, tests/main.cpp): long optimizations whose point is a figure the Release run checks.
# `--all` runs every case, those included (over half an hour on 2 cores; before a release). Other
# arguments go to ctest (e.g. -R mesh).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
all=0
args=()
for a in "$@"; do if [ "$a" = "--all" ]; then all=1; else args+=("$a"); fi; done
source tools/san_config.sh
targets=(test_core test_autodiff test_mesh test_octree test_field test_extract test_optim test_tools mneu_cli)
if [ $all = 0 ]; then
  MNEU_TEST_EXCLUDE="$(grep -v '^#' tools/san_exclude.txt | grep -v '^[[:space:]]*$' | paste -sd';')"
  export MNEU_TEST_EXCLUDE
fi
cmake --build build-san -j"$(nproc)" --target "${targets[@]}"
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:strict_string_checks=1:check_initialization_order=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
export LSAN_OPTIONS="suppressions=$PWD/tools/lsan.supp:print_suppressions=0"
ctest --test-dir build-san --output-on-failure -j"$(nproc)" --timeout 900 "${args[@]}"
