#!/bin/bash
# tools/test_install.sh: installs mneu, moves the installed tree to another prefix (nothing in it may
# name the prefix it was installed to), then builds tools/example against it twice, with CMake
# (find_package(mneu), mneu::mneu) and with pkg-config, both WITHOUT -march=native (the baseline x86-64
# instruction set, as a distribution builds), and runs them: the example checks that structures the
# library laid out read back the same on its side. Also checks the installed CLI: --version names the
# commit and finds the demo's model under the new prefix's share/mneu. Exit 0 when all of that works.
#   bash tools/test_install.sh [BUILD_DIR]
# BUILD_DIR: an existing configured build directory to install from (its libraries and CLI are built
# first); default: a fresh Release build (tests off) in the temporary directory, with ccache when present.
set -euo pipefail
src=$(cd "$(dirname "$0")/.." && pwd)
tmp=$(mktemp -d "${TMPDIR:-/tmp}/mneu_install.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
jobs=${JOBS:-2}
source "$src/tools/generator.sh"
ccache_launcher
build=${1:-}
if [ -z "$build" ]; then
  build=$tmp/build
  cmake -S "$src" -B "$build" -DCMAKE_BUILD_TYPE=Release -DMNEU_BUILD_TESTS=OFF "${launcher[@]}" > "$tmp/configure.log" \
    || { cat "$tmp/configure.log"; exit 1; }
fi
echo "== building the libraries and the CLI in $build"
cmake --build "$build" -j"$jobs" --target mneu_optim mneu_cli
echo "== installing into $tmp/first, then moving it to $tmp/prefix"
cmake --install "$build" --prefix "$tmp/first" > "$tmp/install.log" || { cat "$tmp/install.log"; exit 1; }
mv "$tmp/first" "$tmp/prefix"
p=$tmp/prefix
test -f "$p/lib/cmake/mneu/mneuConfig.cmake"
test -f "$p/include/mneu/field/model.hpp"
test -f "$p/share/mneu/scene_small.safetensors"
pc=$(find "$p" -name mneu.pc | head -1)
test -n "$pc"
if grep -rl "CLI/" "$p/include/mneu" > /dev/null; then
  echo "an installed header includes the CLI:"; grep -rl "CLI/" "$p/include/mneu"; exit 1
fi
if grep -rl -- "-march=native" "$p/lib" > /dev/null; then
  echo "the package exports -march=native:"; grep -rl -- "-march=native" "$p/lib"; exit 1
fi
if grep -rlF "$tmp/first" "$p/lib" "$p/share" > /dev/null; then
  echo "the package names the prefix it was installed to:"; grep -rlF "$tmp/first" "$p/lib" "$p/share"; exit 1
fi
portable=(-march=x86-64 -mtune=generic)
echo "== building tools/example with CMake against the moved package, flags: ${portable[*]}"
cmake -S "$src/tools/example" -B "$tmp/example" -DCMAKE_PREFIX_PATH="$p" -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CXX_FLAGS="${portable[*]}" "${launcher[@]}" > "$tmp/example-configure.log" \
  || { cat "$tmp/example-configure.log"; exit 1; }
cmake --build "$tmp/example" -j"$jobs"
echo "== running it"
"$tmp/example/mneu_example" "$tmp/mesh.ply"
test -s "$tmp/mesh.ply"
echo "== building tools/example with pkg-config ($pc), flags: ${portable[*]}"
# shellcheck disable=SC2046
c++ -std=c++20 -O2 "${portable[@]}" "$src/tools/example/main.cpp" -o "$tmp/example_pc" \
  $(PKG_CONFIG_PATH=$(dirname "$pc") pkg-config --cflags --libs mneu)
"$tmp/example_pc" "$tmp/mesh_pc.ply"
test -s "$tmp/mesh_pc.ply"
echo "== the installed CLI"
"$p/bin/mneu" --version | tee "$tmp/version.txt"
grep -q "(commit " "$tmp/version.txt"
grep -qF "demo model: $p/share/mneu/scene_small.safetensors" "$tmp/version.txt"
echo "test_install: OK"
