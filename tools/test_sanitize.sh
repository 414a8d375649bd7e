#!/usr/bin/env bash
# The library test suites under AddressSanitizer + UndefinedBehaviorSanitizer (CI runs it after
# tools/test.sh): a separate clang build in build-san/ (MNEU_SANITIZE and MNEU_FUZZ: -O1, every report
# fatal, plus libFuzzer's coverage instrumentation so that tools/fuzz.sh reuses the same build), then
# ctest. LeakSanitizer is on, with one suppression (tools/lsan.supp): TBB's own observer bookkeeping.
# By default (CI) the suites of core and autodiff run: every core reader (npy/npz, zip, pickle, .pth,
# safetensors, PNG, EXR), threading, the tape and the fused network, in about 1 minute on 2 cores; the
# field and mesh readers are covered in CI by their fuzz targets (tools/fuzz.sh, same build). The field,
# octree, mesh and optim suites (about 2, 1, 8 and 9 minutes under ASan on 2 cores) and the CLI suite (tests/tools, the mneu executable as child
# processes) would take the CI run past its 20-minute budget: `bash tools/test_sanitize.sh --all` runs
# every suite (run before a release). Other arguments go to ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
all=0
args=()
for a in "$@"; do if [ "$a" = "--all" ]; then all=1; else args+=("$a"); fi; done
source tools/san_config.sh
targets=(test_core test_autodiff)
exclude=(-E '^(field|octree|mesh|optim|tools)$')
if [ $all = 1 ]; then targets+=(test_field test_octree test_mesh test_optim test_tools mneu_cli); exclude=(); fi
cmake --build build-san -j"$(nproc)" --target "${targets[@]}"
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:strict_string_checks=1:check_initialization_order=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
export LSAN_OPTIONS="suppressions=$PWD/tools/lsan.supp:print_suppressions=0"
ctest --test-dir build-san --output-on-failure -j"$(nproc)" --timeout 900 "${exclude[@]}" "${args[@]}"
