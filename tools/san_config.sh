# Sourced by tools/test_sanitize.sh and tools/fuzz.sh: configures build-san/ (clang, ASan + UBSan at -O1,
# libFuzzer coverage, tests and fuzz targets), one build for both.
source tools/generator.sh
ccache_launcher
cmake -S . -B build-san $(generator_for build-san) -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang \
  -DMNEU_SANITIZE=ON -DMNEU_FUZZ=ON -DMNEU_BUILD_TESTS=ON "${launcher[@]}" > /dev/null
