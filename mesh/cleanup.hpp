#pragma once
// mesh/cleanup.hpp: removing floaters from an extracted mesh without breaking it.
//
// Only whole connected components are removed, never single faces, so every component that stays keeps
// its topology (a watertight object stays watertight, with the same Euler characteristic). Components are
// sets of faces joined through shared vertices (topology.hpp face_components; marching tets shares one
// vertex per crossing edge, so this is also edge connectivity on its output). The rules, applied in this
// order:
//   1. crop: a component is kept when at least one of its vertices lies in the closed box
//      [lo, hi] (after `crop_transform`, so the box can be given in the written file's frame). Keeping
//      the intersecting components, not only those wholly inside, keeps an object that the box cuts;
//      cutting faces at the box would open it.
//   2. min_faces: components with fewer faces than this are dropped.
//   3. keep_largest: only the component with the most faces stays (the first one in component order on
//      a tie).
// Vertices no kept face uses are removed (also ones unused before); the remaining vertices keep their
// order, and their colours and per-vertex scalars come along. Faces keep their order. Comments are kept.
#include <cstdint>
#include <optional>

#include <Eigen/Core>

#include <mneu/mesh/mesh.hpp>

namespace mneu {

struct CropBox {
  Eigen::Vector3d lo, hi;
};

struct CleanupOptions {
  std::optional<CropBox> crop;
  Eigen::Matrix4d crop_transform = Eigen::Matrix4d::Identity();  // vertices are tested as T [v; 1]
  std::int64_t min_faces = 0;
  bool keep_largest = false;
  bool any() const { return crop || min_faces > 0 || keep_largest; }
};

struct CleanupReport {
  std::int64_t components_before = 0, components_after = 0;
  std::int64_t faces_removed = 0, vertices_removed = 0;
  std::int64_t removed_by_crop = 0, removed_by_size = 0, removed_by_largest = 0;  // components
};

// Checks a crop box: finite, and lo < hi on every axis (an empty or inverted box throws
// Error(what, axis, ...) naming the axis and both values).
void validate_crop_box(const CropBox& box, const std::string& what = "crop box");

// Cleans m in place as described above. m must have valid face indices (validate_mesh). The result may
// have no faces (everything removed); the caller decides whether that is an error.
CleanupReport cleanup_mesh(Mesh& m, const CleanupOptions& opt);

// Removes vertices no face uses, renumbering faces; colours and scalars follow. Returns how many went.
std::int64_t remove_unused_vertices(Mesh& m);

}  // namespace mneu
