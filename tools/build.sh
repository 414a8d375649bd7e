#!/usr/bin/env bash
# Set-up and a release build into build/ (the CLI lands at build/bin/mneu).
# Extra arguments go to CMake's configure step, e.g. tools/build.sh -DMNEU_NATIVE=OFF for a portable build.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
source tools/generator.sh
cmake -S . -B build $(generator_for build) -DCMAKE_BUILD_TYPE=Release "$@" > /dev/null
cmake --build build -j"$(nproc)"
