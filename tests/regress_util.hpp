#pragma once
// tests/regress_util.hpp: runs a reader over every file of tests/data/regress/<folder> (test_regress.cpp
// of each layer). A file passes when the reader returns or throws mneu::Error; any other exception
// fails the test with the file's name (a crash fails the whole binary).
#include <doctest/doctest.h>

#include <algorithm>
#include <exception>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <mneu/core/error.hpp>

namespace regress {

// Returns the number of files that the reader rejected with mneu::Error.
inline int each(const std::string& folder, const std::function<void(const std::string&)>& read) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(MNEU_TEST_DATA) / "regress" / folder;
  std::vector<std::string> files;
  if (fs::is_directory(dir))
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_regular_file()) files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  int rejected = 0;
  for (const auto& f : files) {
    INFO("regression input " << f);
    try {
      read(f);
    } catch (const mneu::Error& e) {
      ++rejected;
      // The message names the file (or the name given to the reader) and says what was wrong.
      CHECK(std::string(e.what()).size() > f.size());
    } catch (const std::exception& e) {
      FAIL_CHECK("escaped with an exception other than mneu::Error: " << e.what());
    }
  }
  return rejected;
}

}  // namespace regress
