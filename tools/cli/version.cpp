// Compiled alone (outside unity batches): the generated commit header changes with every commit.
#include "version.hpp"

#include "mneu_commit.hpp"  // generated in the build tree by cmake/git_commit.cmake

#ifndef MNEU_VERSION
#define MNEU_VERSION "unknown"
#endif

namespace mneu::cli {
std::string version_text() { return std::string("mneu ") + MNEU_VERSION + " (commit " + MNEU_GIT_COMMIT + ")"; }
}  // namespace mneu::cli
