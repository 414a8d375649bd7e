// The suites' main: doctest's, plus MNEU_TEST_EXCLUDE, a ';'-separated list of test-case name patterns
// (doctest wildcards, no commas) to leave out. tools/test_sanitize.sh uses it to keep CI's sanitizer
// pass within budget; the command line's own filters still apply.
#define DOCTEST_CONFIG_IMPLEMENT
#include <doctest/doctest.h>

#include <cstdlib>
#include <sstream>
#include <string>

int main(int argc, char** argv) {
  doctest::Context ctx;
  if (const char* ex = std::getenv("MNEU_TEST_EXCLUDE")) {
    std::istringstream in(ex);
    std::string pat;
    while (std::getline(in, pat, ';'))
      if (!pat.empty()) ctx.addFilter("test-case-exclude", pat.c_str());
  }
  ctx.applyCommandLine(argc, argv);
  return ctx.run();
}
