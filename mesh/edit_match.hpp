#pragma once
// mesh/edit_match.hpp: reading an edit: what changed between the source mesh mneu extracted and
// the target mesh the user saved.
//
// Meshes are matched by position, never by index (Blender reorders vertices on export), and against the
// other mesh's SURFACE rather than its vertices: each vertex is compared with the closest point on the
// other mesh's triangles (mesh/closest_point.hpp), so a re-triangulated or
// subdivided but unmoved surface reads as unchanged, and a colour is compared with the source colour
// interpolated barycentrically at that closest point.
//
// Rules, with d the distance of a vertex to the other mesh's surface:
//  target vertex: d <= tol                                    -> Unchanged
//                 else its connected piece of the target has no unchanged vertex (a new object),
//                 or its closest source point lies on a boundary edge of the source (it extends past
//                 an open border, e.g. fills a hole), or d > move_radius  -> Added
//                 else                                         -> Moved
//  source vertex: the mirror image against the target surface: Unchanged / Moved / Removed. A deleted
//                 region leaves a hole whose rim is a boundary of the target, and the deleted source
//                 vertices have their closest target point on that rim -> Removed; the source side of a
//                 deformation sees the moved surface in front of it (an interior point) -> Moved.
//  painted:       an Unchanged or Moved target vertex whose RGB differs from the source colour at its
//                 closest point by more than color_tol in some channel (alpha ignored). Added vertices
//                 carry new colours by definition and are not counted as painted.
// Defaults, relative to the mean edge length h of the source mesh: tol = 0.1 h (an unmoved surface
// re-triangulated with smoothing moves off the old facets by about h^2 / 8R, far less; PLY/OBJ rounding is
// ~1e-6), move_radius = 10 h; color_tol = 0.05 in [0,1] display units (the success bound for
// painted colours, and ~13 uchar steps, well above PLY quantisation and interpolation error).
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include <mneu/core/tensor.hpp>
#include <mneu/mesh/closest_point.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu {

struct EditMatchOptions {
  double tol = -1;           // distance up to which a vertex is unchanged; < 0: tol_edges x mean edge
  double move_radius = -1;   // distance up to which a changed vertex is moved; < 0: move_edges x mean edge
  double tol_edges = 0.1;
  double move_edges = 10.0;
  double color_tol = 0.05;   // max |RGB difference| ([0,1] display values) beyond which a vertex is painted
};

enum class TargetLabel : std::uint8_t { Unchanged, Moved, Added };
enum class SourceLabel : std::uint8_t { Unchanged, Moved, Removed };

struct EditDiff {
  std::vector<TargetLabel> target;           // #target V
  std::vector<std::uint8_t> painted;         // #target V: 1 where the colour was edited
  std::vector<SourceLabel> source;           // #source V
  std::vector<SurfacePoint> target_match;    // #target V: closest point on the source surface
  std::vector<SurfacePoint> source_match;    // #source V: closest point on the target surface

  std::int64_t unchanged = 0, moved = 0, added = 0;               // target vertices
  std::int64_t source_unchanged = 0, source_moved = 0, removed = 0;
  std::int64_t n_painted = 0;
  bool colors_compared = false;  // both meshes carry colours
  // Union of moved, added and painted target vertices and moved and removed source vertices (empty when
  // nothing was detected).
  Eigen::AlignedBox3f region;

  double mean_edge = 0, tol = 0, move_radius = 0, color_tol = 0;  // the thresholds used

  bool empty() const { return region.isEmpty(); }
  // One line: "target: 10234 vertices: 9800 unchanged, 120 moved, 314 added; source: 10120 vertices:
  // 9920 unchanged, 0 moved, 200 removed; colours: 512 painted; edited region bbox [..] - [..]; thresholds ...".
  std::string summary() const;
};

// source: the extracted mesh; target: the edited one. Both valid with faces (Error(name, ...) otherwise).
EditDiff classify_edit(const Mesh& source, const Mesh& target, const EditMatchOptions& opt = {});

}  // namespace mneu
