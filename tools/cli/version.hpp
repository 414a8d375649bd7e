#pragma once
// tools/cli/version.hpp: `mneu --version`: the project version (CMakeLists.txt) and the commit built.
#include <string>

namespace mneu::cli {
// "mneu 0.1.0 (commit 0123456789ab)"; "-dirty" after the commit when the tree had changes.
std::string version_text();
}  // namespace mneu::cli
