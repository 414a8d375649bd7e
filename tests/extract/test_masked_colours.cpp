// Colour extraction through a camera set with masks: a pair counts only inside its camera's mask.
#include <doctest/doctest.h>

#include <map>
#include <set>

#include <mneu/extract/extract.hpp>
#include <mneu/extract/masked_colours.hpp>
#include <mneu/mesh/mesh.hpp>

namespace test_masked_colours {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using Eigen::Index;

namespace {
ColourExtractionOptions fast() {
  ColourExtractionOptions o;
  o.render.n_samples = 16;
  o.render.n_importance = 16;
  o.render.up_sample_steps = 2;
  return o;
}

// Four sphere cameras: 0 masked to nothing, 1 without a mask, 2 masked to its left half, 3 to everything.
CameraSet masked_rig() {
  CameraSet cs;
  cs.cameras = sphere_cameras(4, 2.5, 32, 32, 0.9);
  auto mask = [](int keep_below_x) {
    Image8 m{32, 32, 1, std::vector<std::uint8_t>(32 * 32, 0)};
    for (int y = 0; y < 32; ++y)
      for (int x = 0; x < keep_below_x; ++x) m.at(x, y, 0) = 255;
    return m;
  };
  cs.masks = {mask(0), Image8{}, mask(16), mask(32)};
  return cs;
}

// (camera, vertex) of pair k: the camera is the one whose centre is the pair's ray origin.
std::pair<int, Index> key_of(const VisiblePairs& vp, std::size_t k, const std::vector<Camera>& cams) {
  int cam = -1;
  for (std::size_t c = 0; c < cams.size(); ++c)
    if ((cams[c].centre().cast<float>().transpose() - vp.rays.row(Index(k)).head<3>()).norm() < 1e-5f) cam = int(c);
  return {cam, vp.vertex[k]};
}

std::set<std::pair<int, Index>> pair_keys(const VisiblePairs& vp, const std::vector<Camera>& cams) {
  std::set<std::pair<int, Index>> keys;
  for (std::size_t k = 0; k < vp.vertex.size(); ++k) keys.insert(key_of(vp, k, cams));
  return keys;
}
}  // namespace

TEST_CASE("masked visible pairs are the unmasked ones whose vertex projects inside its camera's mask") {
  NeusModel model(ModelConfig::small(), 11);
  const Mesh m = grid_surface(model, 20);
  const Tensorf N = vertex_normals(m);
  const CameraSet cs = masked_rig();
  const VisiblePairs all = visible_pairs(model, m.V, N, cs.cameras, fast());
  const VisiblePairs masked = visible_pairs(model, m.V, N, cs, fast());
  std::set<std::pair<int, Index>> expect;
  std::map<std::pair<int, Index>, Eigen::RowVector3f> rgb;
  for (const auto& key : pair_keys(all, cs.cameras)) {
    Eigen::Vector2d px;
    REQUIRE(cs.cameras[std::size_t(key.first)].project(m.V.row(key.second).transpose().cast<double>(), &px));
    if (cs.in_mask(std::size_t(key.first), px)) expect.insert(key);
  }
  const auto got = pair_keys(masked, cs.cameras);
  CHECK(got == expect);
  int per_cam[4] = {0, 0, 0, 0};
  for (const auto& k : got) ++per_cam[k.first];
  MESSAGE("pairs per camera, masked: " << per_cam[0] << " " << per_cam[1] << " " << per_cam[2] << " " << per_cam[3]
                                       << " of " << all.vertex.size() << " unmasked");
  CHECK(per_cam[0] == 0);  // masked to nothing
  CHECK(per_cam[1] > 0);   // no mask: every pair of the camera
  CHECK(per_cam[2] > 0);
  CHECK(got.size() < pair_keys(all, cs.cameras).size());
  // The same rays render the same colours.
  for (std::size_t k = 0; k < all.vertex.size(); ++k) rgb[key_of(all, k, cs.cameras)] = all.rgb.row(Index(k));
  for (std::size_t k = 0; k < masked.vertex.size(); ++k)
    CHECK((rgb.at(key_of(masked, k, cs.cameras)) - masked.rgb.row(Index(k))).cwiseAbs().maxCoeff() < 1e-5f);
}

TEST_CASE("masked colour extraction averages the pairs inside the masks; without masks it is the camera-list one") {
  NeusModel model(ModelConfig::small(), 11);
  const Mesh m = grid_surface(model, 20);
  const Tensorf N = vertex_normals(m);
  const CameraSet cs = masked_rig();
  const ColourExtraction ce = colour_extraction(model, m.V, N, cs, fast());
  const VisiblePairs vp = visible_pairs(model, m.V, N, cs, fast());
  std::vector<float> views(std::size_t(m.V.rows()), 0.f);
  Eigen::MatrixXd sum = Eigen::MatrixXd::Zero(m.V.rows(), 3);
  for (std::size_t k = 0; k < vp.vertex.size(); ++k) {
    views[std::size_t(vp.vertex[k])] += 1;
    sum.row(vp.vertex[k]) += vp.rgb.row(Index(k)).cast<double>();
  }
  CHECK(ce.views == views);
  for (Index i = 0; i < m.V.rows(); ++i) {
    if (views[std::size_t(i)] == 0) {
      CHECK(ce.C(i, 0) == 0.5f);
      continue;
    }
    const Eigen::RowVector3d mean = sum.row(i) / double(views[std::size_t(i)]);
    CHECK((ce.C.row(i).head<3>().cast<double>() - mean).cwiseAbs().maxCoeff() < 1e-5);
  }
  // No camera with a mask: the same bytes as the camera-list function.
  CameraSet plain;
  plain.cameras = cs.cameras;
  const ColourExtraction a = colour_extraction(model, m.V, N, plain, fast());
  const ColourExtraction b = colour_extraction(model, m.V, N, cs.cameras, fast());
  CHECK((a.C.array() == b.C.array()).all());
  CHECK(a.views == b.views);
}

}  // namespace test_masked_colours
