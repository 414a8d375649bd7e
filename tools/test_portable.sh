#!/usr/bin/env bash
# A portable build (-DMNEU_NATIVE=OFF: baseline x86-64, no AVX2 or AVX-512, so the GEMM's portable
# micro-kernel) of the two lowest layers, and their suites: the tape, the fused network and the kernel's
# products, edges, bounds and 1-vs-2-thread bytes on the path a machine without AVX runs. CI runs it
# after the sanitizer pass; the layers above call the same kernel and build the same way.
set -euo pipefail
cd "$(dirname "$0")/.."
source tools/generator.sh
ccache_launcher
cmake -S . -B build-portable $(generator_for build-portable) -DCMAKE_BUILD_TYPE=Release -DMNEU_NATIVE=OFF \
  -DMNEU_BUILD_TESTS=ON "${launcher[@]}" > /dev/null
cmake --build build-portable -j"$(nproc)" --target test_core test_autodiff
ctest --test-dir build-portable --output-on-failure -j"$(nproc)" -R '^(core|autodiff)$'
