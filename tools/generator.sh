# Sourced by the scripts that configure a build (tools/build.sh, san_config.sh, test_install.sh,
# test_portable.sh). `generator_for DIR` prints "-G Ninja" for a build
# directory that does not exist yet: Ninja compiles a target's sources while the libraries it links are
# still building, where Make waits for each library first (with unity batches, a clean sanitizer build
# took 7 min 47 s with Make, 5 min 2 s with Ninja, here). A directory configured before keeps its
# generator (CMake refuses to switch one), so an older Make build tree still works.
generator_for() {
  if [ ! -f "$1/CMakeCache.txt" ] && command -v ninja > /dev/null; then echo "-G Ninja"; fi
}

# `ccache_launcher` sets the array `launcher` to the CMake options that compile through ccache where it
# is installed, to nothing elsewhere.
ccache_launcher() {
  launcher=()
  if command -v ccache > /dev/null; then
    launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
  fi
}
