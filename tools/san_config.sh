# Sourced by tools/test_sanitize.sh and tools/fuzz.sh: configures build-san/ (clang, ASan + UBSan at -O1,
# libFuzzer coverage, tests and fuzz targets), one build for both.
launcher=()
command -v ccache > /dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
source tools/generator.sh
cmake -S . -B build-san $(generator_for build-san) -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang \
  -DMNEU_SANITIZE=ON -DMNEU_FUZZ=ON -DMNEU_BUILD_TESTS=ON "${launcher[@]}" > /dev/null
