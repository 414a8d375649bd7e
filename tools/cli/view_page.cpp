// tools/cli/view_page.cpp: see view_page.hpp.
#include "view_page.hpp"

#include <filesystem>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>

namespace mneu::cli::view {

namespace {

std::string replace_marker(std::string page, const std::string& marker, const std::string& with) {
  const auto at = page.find(marker);
  if (at == std::string::npos) throw Error("tools/view/index.html", "", "has no marker " + marker);
  return page.replace(at, marker.size(), with);
}

// Text inside <script> or <style> ends at the first "</"-tag of its kind; break any inside the file
// ("<\/script" means the same in JavaScript strings and regular expressions, where such text can occur).
std::string escape_closing(const std::string& text, const std::string& tag) {
  std::string out;
  const std::string close = "</" + tag;
  std::size_t from = 0;
  for (std::size_t at; (at = text.find(close, from)) != std::string::npos; from = at + close.size())
    out += text.substr(from, at - from) + "<\\/" + tag;
  return out + text.substr(from);
}

std::string inline_script(const std::string& js) { return "<script>\n" + escape_closing(js, "script") + "\n</script>\n"; }

}  // namespace

ThreeJs read_three(const std::string& dir) {
  namespace fs = std::filesystem;
  ThreeJs t;
  const std::string files[2] = {dir + "/build/three.min.js", dir + "/examples/js/controls/OrbitControls.js"};
  for (const auto& f : files) {
    std::error_code ec;
    if (!fs::is_regular_file(f, ec))
      throw Error(f, "", "not found: the viewer needs three.js from Debian's libjs-three (apt-get install libjs-three), "
                         "or --three DIR pointing at a copy with the same layout");
  }
  t.three = read_file(files[0]);
  t.orbit_controls = read_file(files[1]);
  return t;
}

std::string served_page() {
  std::string page(asset("index.html"));
  page = replace_marker(page, "<!--MNEU_STYLE-->", "<link rel=\"stylesheet\" href=\"viewer.css\">");
  page = replace_marker(page, "<!--MNEU_SCRIPTS-->",
                        "<script src=\"three/three.min.js\"></script>\n<script src=\"three/OrbitControls.js\"></script>\n"
                        "<script src=\"viewer.js\"></script>");
  return replace_marker(page, "<!--MNEU_DATA-->", "");
}

std::string static_page(const ThreeJs& three, const std::string& data_json) {
  std::string page(asset("index.html"));
  // '<' occurs in JSON only inside strings, where \u003c means the same: no "</script", "<!--" or marker
  // is left in the data. The data goes in first, the files after it (none can hold a marker then).
  std::string data;
  data.reserve(data_json.size());
  for (char c : data_json) c == '<' ? data += "\\u003c" : data += c;
  page = replace_marker(page, "<!--MNEU_DATA-->", "<script type=\"application/json\" id=\"mneu-data\">" + data + "</script>");
  page = replace_marker(page, "<!--MNEU_STYLE-->", "<style>\n" + escape_closing(std::string(asset("viewer.css")), "style") + "</style>");
  return replace_marker(page, "<!--MNEU_SCRIPTS-->",
                        inline_script(three.three) + inline_script(three.orbit_controls) +
                            inline_script(std::string(asset("viewer.js"))));
}

}  // namespace mneu::cli::view
