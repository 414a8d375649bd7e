// tests/tools/test_cli_readme.cpp: the README's command blocks run as written. The tour ("A five-minute
// tour") on the demo's model, and "Your NeuS checkpoint" on a checkpoint PyTorch wrote
// (tests/data/neus/ckpt_001000.pth, SDF scale 1.5) with a NeuS/IDR folder made here (12 small views, a
// scale_mat that is not the identity). Each indented line of the section's code is a shell line:
// `VAR=value` (the test gives CKPT, DATA and SCALE its own values; others keep the README's, relative to
// the source tree), a comment, or a `build/bin/mneu ...` command, run in a scratch folder; where a comment
// says to edit or pose source.ply, the test writes edited.ply and posed.ply. Every command must succeed.
#include <doctest/doctest.h>

#include <unistd.h>

#include <Eigen/LU>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <regex>
#include <sstream>

#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include "neus_case.hpp"
#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/mesh/ply.hpp>

namespace test_cli_readme {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;

namespace {

const fs::path kSource = fs::path(MNEU_TEST_DATA).parent_path().parent_path();

// The README section titled `title` ("## title"): its indented code blocks, each a list of lines.
std::vector<std::vector<std::string>> section_blocks(const std::string& title) {
  std::ifstream in(kSource / "README.md");
  std::string line;
  bool inside = false, in_block = false;
  std::vector<std::vector<std::string>> blocks;
  while (std::getline(in, line)) {
    if (line.rfind("## ", 0) == 0) inside = line == "## " + title;
    const bool code = inside && line.rfind("    ", 0) == 0 && line.find_first_not_of(' ') != std::string::npos;
    if (code && !in_block) blocks.emplace_back();
    if (code) blocks.back().push_back(line.substr(4));
    in_block = code || (in_block && line.empty());  // a blank line inside a block continues it
  }
  return blocks;
}

// The section's command lines: those of every block that starts with a command or a variable (a block
// listing files, such as the demo's outputs, is not one).
std::vector<std::string> section_code(const std::string& title) {
  std::vector<std::string> code;
  for (const auto& b : section_blocks(title))
    if (b.front().rfind("build/bin/mneu ", 0) == 0 || std::regex_search(b.front(), std::regex("^[A-Z_]+=")))
      code.insert(code.end(), b.begin(), b.end());
  return code;
}

std::string strip_comment(const std::string& s) {
  const auto p = s.find("  #");
  std::string t = p == std::string::npos ? s : s.substr(0, p);
  while (!t.empty() && t.back() == ' ') t.pop_back();
  return t;
}

// The README's edit done by hand: the mesh grown 4 % about its centre (geometry) and its +x half painted
// red (colour); a posed copy turned 8 degrees about z. Both without mneu's comments, as Blender saves.
void write_hand_edits(const fs::path& dir) {
  Mesh m = read_mesh((dir / "source.ply").string());
  const Eigen::RowVector3f c = m.V.colwise().mean();
  Mesh edited = m, posed = m;
  edited.comments.clear();
  posed.comments.clear();
  const float a = 8.f * float(M_PI) / 180.f;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const Eigen::RowVector3f d = m.V.row(i) - c;
    edited.V.row(i) = c + 1.04f * d;
    if (d.x() > 0 && edited.has_colors()) edited.C.row(i) << 0.9f, 0.1f, 0.1f, 1.f;
    posed.V.row(i) << c.x() + std::cos(a) * d.x() - std::sin(a) * d.y(), c.y() + std::sin(a) * d.x() + std::cos(a) * d.y(),
        m.V(i, 2);
  }
  write_mesh((dir / "edited.ply").string(), edited);
  write_mesh((dir / "posed.ply").string(), posed);
}

// Runs the section's lines in `dir`; returns the outputs of the commands in order.
std::vector<std::string> run_section(const std::string& title, const fs::path& dir,
                                     const std::map<std::string, std::string>& given) {
  const std::vector<std::string> code = section_code(title);
  REQUIRE_FALSE(code.empty());
  std::map<std::string, std::string> vars = given;
  std::vector<std::string> outs;
  const std::regex assign("^([A-Z_]+)=(\\S+)");
  for (const std::string& raw : code) {
    const std::string line = strip_comment(raw);
    std::smatch mm;
    if (std::regex_search(line, mm, assign)) {
      if (!vars.count(mm[1])) vars[mm[1]] = (kSource / std::string(mm[2])).string();
      continue;
    }
    if (line.empty() || line[0] == '#') continue;
    REQUIRE(line.rfind("build/bin/mneu ", 0) == 0);
    std::string cmd = line.substr(std::string("build/bin/mneu ").size());
    for (const auto& [k, v] : vars)
      for (std::size_t p; (p = cmd.find("$" + k)) != std::string::npos;) cmd.replace(p, k.size() + 1, "'" + v + "'");
    CAPTURE(line);
    const CliResult r = run_cli("--threads 2 " + cmd, dir.string());
    INFO(r.out);
    REQUIRE(r.status == 0);
    outs.push_back(r.out);
    if (fs::exists(dir / "source.ply") && !fs::exists(dir / "edited.ply")) write_hand_edits(dir);
  }
  return outs;
}

// A NeuS/IDR folder of 12 views (16 x 16), with scale_mat = [2 I | (0.5, -1, 3)] for every camera.
void write_case(const fs::path& dir) {
  Eigen::Matrix4d S = Eigen::Matrix4d::Identity();
  S.topLeftCorner<3, 3>() *= 2.0;
  S.block<3, 1>(0, 3) << 0.5, -1.0, 3.0;
  write_neus_case(dir, 12, 16, S, 120);
}

}  // namespace

TEST_CASE("README: the tour's commands run as written") {
  const Scratch s("readme_tour");
  const auto outs = run_section("A five-minute tour", s.dir, {});
  CHECK(outs.size() >= 7);
  for (const char* f : {"views/view_003.png", "source.ply", "edited.safetensors", "m.json", "views_edited/view_000.png",
                        "grad.ply", "trace.txt", "posed/view_003.png"})
    CHECK_MESSAGE(fs::exists(s.dir / f), f);
}

TEST_CASE("README: \"Your NeuS checkpoint\" runs as written on a PyTorch checkpoint and its NeuS/IDR folder") {
  const Scratch s("readme_ckpt");
  write_case(s.dir / "case");
  const auto outs = run_section("Your NeuS checkpoint", s.dir,
                                {{"CKPT", std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth"},
                                 {"DATA", (s.dir / "case").string()},
                                 {"SCALE", "1.5"}});
  REQUIRE(outs.size() == 6);
  // info and import took the scale and the dataset's scale_mat, and said nothing was assumed.
  CHECK(outs[0].find("scale 1.5") != std::string::npos);
  CHECK(outs[0].find("translation 0.5 -1 3") != std::string::npos);
  CHECK(outs[1].find("assum") == std::string::npos);
  const nlohmann::json info = nlohmann::json::parse(run_cli("info --json model.safetensors", s.dir.string()).out);
  CHECK(info["config"]["scale_mat"][0][0] == 2.0);
  CHECK(info["config"]["scale_mat"][1][3] == -1.0);
  CHECK(info["config"]["sdf"]["scale"] == 1.5);
  // The mesh is in the dataset's world: NeuS space (inside the unit sphere) scaled 2 and moved by t.
  const Mesh src = read_mesh((s.dir / "source.ply").string());
  const Eigen::RowVector3f lo = src.V.colwise().minCoeff(), hi = src.V.colwise().maxCoeff();
  CHECK((lo.array() > Eigen::Array3f(0.5f - 2.f, -1.f - 2.f, 3.f - 2.f).transpose()).all());
  CHECK((hi.array() < Eigen::Array3f(0.5f + 2.f, -1.f + 2.f, 3.f + 2.f).transpose()).all());
  CHECK(src.has_colors());
  // The dataset views asked for, named by camera, at the dataset's size; the orbit about -y.
  for (int i : {0, 5, 10}) {
    char f[32];
    std::snprintf(f, sizeof f, "views/view_%03d.png", i);
    REQUIRE(fs::exists(s.dir / f));
    CHECK(read_png((s.dir / f).string()).width == 16);
  }
  CHECK_FALSE(fs::exists(s.dir / "views/view_001.png"));
  CHECK(outs[4].find("camera 10") != std::string::npos);
  CHECK(fs::exists(s.dir / "orbit/view_003.png"));
  CHECK(outs[5].find("orbit about -y") != std::string::npos);
}

}  // namespace test_cli_readme
