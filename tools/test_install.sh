#!/bin/bash
# tools/test_install.sh: installs mneu into a temporary prefix, builds tools/example against the
# installed package (find_package(mneu), mneu::mneu) and runs it. Exit 0 when all of that works.
#   bash tools/test_install.sh [BUILD_DIR]
# BUILD_DIR: an existing configured build directory to install from (its libraries and CLI are built
# first); default: a fresh Release build (tests off) in the temporary directory, with ccache when present.
set -euo pipefail
src=$(cd "$(dirname "$0")/.." && pwd)
tmp=$(mktemp -d "${TMPDIR:-/tmp}/mneu_install.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
jobs=${JOBS:-2}
launcher=()
if command -v ccache > /dev/null; then
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
fi
build=${1:-}
if [ -z "$build" ]; then
  build=$tmp/build
  cmake -S "$src" -B "$build" -DCMAKE_BUILD_TYPE=Release -DMNEU_BUILD_TESTS=OFF "${launcher[@]}" > "$tmp/configure.log" \
    || { cat "$tmp/configure.log"; exit 1; }
fi
echo "== building the libraries and the CLI in $build"
cmake --build "$build" -j"$jobs" --target mneu_optim mneu_cli
echo "== installing into $tmp/prefix"
cmake --install "$build" --prefix "$tmp/prefix" > "$tmp/install.log" || { cat "$tmp/install.log"; exit 1; }
test -f "$tmp/prefix/lib/cmake/mneu/mneuConfig.cmake"
test -f "$tmp/prefix/include/mneu/field/model.hpp"
if grep -rl "CLI/" "$tmp/prefix/include/mneu" > /dev/null; then
  echo "an installed header includes the CLI:"; grep -rl "CLI/" "$tmp/prefix/include/mneu"; exit 1
fi
echo "== building tools/example against the installed package"
cmake -S "$src/tools/example" -B "$tmp/example" -DCMAKE_PREFIX_PATH="$tmp/prefix" -DCMAKE_BUILD_TYPE=Release \
  "${launcher[@]}" > "$tmp/example-configure.log" || { cat "$tmp/example-configure.log"; exit 1; }
cmake --build "$tmp/example" -j"$jobs"
echo "== running the example"
"$tmp/example/mneu_example" "$tmp/mesh.ply"
test -s "$tmp/mesh.ply"
"$tmp/prefix/bin/mneu" --version
echo "test_install: OK"
