#pragma once
// core/error.hpp: the one error type of mneu.
//
// Library code never aborts on bad input: it throws mneu::Error, a value carrying the file, the place
// in it (byte offset, line, element name) and what was expected. The CLI catches it, prints
// `mneu: error: <what>` and exits with status 1. Callers embedding the library catch it the same way.
#include <cstdio>
#include <stdexcept>
#include <string>
#include <string_view>

namespace mneu {

struct Error : std::runtime_error {
  std::string file;   // the file (or object) at fault; may be empty
  std::string where;  // "byte 1234", "line 7", "vertex 12", "sdf.lin3.weight_v"; may be empty
  std::string detail; // what was found and what was expected

  Error(std::string file_, std::string where_, std::string detail_)
      : std::runtime_error(compose(file_, where_, detail_)), file(std::move(file_)),
        where(std::move(where_)), detail(std::move(detail_)) {}
  explicit Error(std::string detail_) : Error("", "", std::move(detail_)) {}

  static std::string compose(const std::string& f, const std::string& w, const std::string& d) {
    std::string s;
    if (!f.empty()) s += f + ": ";
    if (!w.empty()) s += w + ": ";
    return s + d;
  }
};

// Shows a token read from a file in an Error's detail: quoted, at most 32 characters, non-printable
// bytes as '?' (so a binary file's garbage cannot garble the message). The PLY and OBJ readers use it.
inline std::string quote_token(std::string_view s) {
  std::string q = "'";
  for (std::size_t i = 0; i < s.size() && i < 32; ++i) q += (s[i] >= 32 && s[i] < 127) ? s[i] : '?';
  if (s.size() > 32) q += "...";
  return q + "'";
}

// A number in a message: printf's %g with `digits` significant digits.
inline std::string format_number(double v, int digits = 6) {
  char b[40];
  std::snprintf(b, sizeof b, "%.*g", digits, v);
  return b;
}

// Usage errors (bad command-line options) exit with status 2 rather than 1.
struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace mneu
