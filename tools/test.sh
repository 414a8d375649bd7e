#!/usr/bin/env bash
# Set-up, build and the whole test suite (what CI runs).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/build.sh "$@"
# No library function over 80 lines but those in tools/long_functions.txt.
python3 tools/check_function_length.py
ctest --test-dir build --output-on-failure -j"$(nproc)"
