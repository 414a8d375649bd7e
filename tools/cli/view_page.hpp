#pragma once
// tools/cli/view_page.hpp: the viewer's page (tools/view/: index.html, viewer.js, viewer.css, embedded
// in the binary at build time) and three.js, read from Debian's libjs-three (r111: build/three.min.js and
// the non-module examples/js/controls/OrbitControls.js, which adds THREE.OrbitControls).
//
// The page template holds three markers: <!--MNEU_STYLE-->, <!--MNEU_SCRIPTS--> and <!--MNEU_DATA-->.
// Served, they become links to the server's fixed routes; in a static report, the files themselves
// inline and the data as a JSON script element, so that the page works from file://.
#include <string>
#include <string_view>

namespace mneu::cli::view {

constexpr const char* kDefaultThreeDir = "/usr/share/javascript/three";

// The embedded asset of that name ("index.html", "viewer.js", "viewer.css"); empty when there is none.
std::string_view asset(std::string_view name);

struct ThreeJs {
  std::string three, orbit_controls;  // file contents
};
// Reads both files under dir; Error naming the missing file and the package otherwise.
ThreeJs read_three(const std::string& dir);

// The page as `mneu view` serves it (scripts and style by URL).
std::string served_page();
// The self-contained page: style, three.js and the viewer inline, `data_json` (a JSON object) as the
// element <script type="application/json" id="mneu-data">.
std::string static_page(const ThreeJs& three, const std::string& data_json);

}  // namespace mneu::cli::view
