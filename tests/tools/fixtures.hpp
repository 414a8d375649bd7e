#pragma once
// The tools suite's shared fixtures: scratch folders under the system's temp folder and a small SDF
// volume for `mneu extract --grid`.
#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include <mneu/core/npy.hpp>

namespace test_fixtures {

// temp/mneu_test_<suite>, created if missing (kept between the suite's cases).
inline std::filesystem::path suite_dir(const std::string& suite) {
  const std::filesystem::path d = std::filesystem::temp_directory_path() / ("mneu_test_" + suite);
  std::filesystem::create_directories(d);
  return d;
}

// temp/mneu_test_<suite>/<name>, emptied and created: one case's own folder.
inline std::filesystem::path fresh_dir(const std::string& suite, const std::string& name) {
  const std::filesystem::path d = std::filesystem::temp_directory_path() / ("mneu_test_" + suite) / name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

// dir/s.npy: the SDF of the sphere of radius 0.6 on the n^3 nodes of [-1, 1]^3 (node (i*n + j)*n + k at
// (x_i, y_j, z_k)), as `mneu extract --grid` reads it. Returns its path.
inline std::string sphere_npy(const std::filesystem::path& dir, int n = 12) {
  std::vector<float> v(std::size_t(n) * n * n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k) {
        const float x = -1 + 2.f * i / (n - 1), y = -1 + 2.f * j / (n - 1), z = -1 + 2.f * k / (n - 1);
        v[(std::size_t(i) * n + j) * n + k] = std::sqrt(x * x + y * y + z * z) - 0.6f;
      }
  const std::string p = (dir / "s.npy").string();
  mneu::write_npy(p, v.data(), {n, n, n});
  return p;
}

}  // namespace test_fixtures
