#!/usr/bin/env bash
# Compares the candidates for mneu's network kernel on the network's chunk products, single-threaded
# (tools/bench/gemm_libs/compare.cpp): Eigen, OpenBLAS, BLIS and libxsmm from Debian against mneu's own
# micro-kernel. Not part of the build or CI: it installs the three libraries' -dev packages if missing.
#   tools/bench/bench_gemm_libs.sh [BUILD_DIR]     (default build; mneu built there with MNEU_NATIVE=ON)
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-build}
pkgs=(libopenblas-pthread-dev libblis-pthread-dev libxsmm-dev)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
g++ -std=c++20 -O3 -march=native -DEIGEN_DONT_PARALLELIZE -I"$build/include" -I/usr/include/eigen3 \
  -I/usr/include/x86_64-linux-gnu/openblas-pthread \
  tools/bench/gemm_libs/compare.cpp -o "$out/compare" \
  "$build/libmneu_autodiff.a" "$build/libmneu_core.a" \
  /usr/lib/x86_64-linux-gnu/openblas-pthread/libopenblas.so /usr/lib/x86_64-linux-gnu/blis-pthread/libblis.so \
  -L/usr/lib -lxsmm -lxsmmnoblas -ltbb -lpthread -ldl -lm
"$out/compare"
