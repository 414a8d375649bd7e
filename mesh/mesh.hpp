#pragma once
// mesh/mesh.hpp: the coloured triangle mesh of mneu, its checks, a few geometric helpers, and file I/O
// dispatching on the extension (.ply -> mesh/ply.hpp, .obj -> mesh/obj.hpp).
//
// Conventions (DESIGN.md): triangles are counter-clockwise seen from outside, so the right-hand normal
// (v1 - v0) x (v2 - v0) points outward. Colours are display values in [0,1] exactly as the file stores
// them (PLY bytes / 255, OBJ floats), with no sRGB <-> linear conversion. Coordinates are whatever the
// file holds (no axis change here; NeuS space vs world is handled by the caller through scale_mat).
// Vertex order is not stable across tools (Blender reorders on export): match meshes by position.
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include <mneu/core/tensor.hpp>

namespace mneu {

using FaceMat = Eigen::Matrix<std::int32_t, Eigen::Dynamic, 3, Eigen::RowMajor>;

struct Mesh {
  Tensor<float> V;  // #V x 3 positions
  FaceMat F;        // #F x 3 vertex indices of triangles, counter-clockwise seen from outside
  Tensor<float> C;  // #V x 4 RGBA display values in [0,1] as stored, or 0 rows when the file has none
  // Extra per-vertex float properties by name (e.g. "views", "grad_mag"), each of length #V.
  std::vector<std::pair<std::string, std::vector<float>>> scalars;
  std::vector<std::string> comments;  // PLY comment lines (without the "comment " prefix)
  bool has_colors() const { return C.rows() == V.rows() && V.rows() > 0; }
};

// Checks what every consumer of a mesh relies on; throws Error(name, where, detail) with where =
// "mesh", "vertex i", "face j", "colours" or "scalar <name>" at the first problem:
//  - no vertices or no faces when require_faces (otherwise only a mesh with no vertices and no faces
//    passes empty: a point set is fine, faces without vertices are not);
//  - V not #V x 3, a NaN/Inf coordinate;
//  - a face index outside [0, #V), a degenerate face repeating an index;
//  - C neither empty nor #V x 4, a scalar whose length is not #V.
void validate_mesh(const Mesh& m, const std::string& name, bool require_faces = true);

// The helpers below expect a mesh whose face indices are in range (validate_mesh).
// N #F x 3 unit outward normals of the faces; a zero-area face gets (0,0,0).
Tensor<float> face_normals(const Mesh& m);
// N #V x 3 unit vertex normals: the area-weighted sum of the adjacent face normals, normalised;
// (0,0,0) for vertices no face uses (or whose faces cancel).
Tensor<float> vertex_normals(const Mesh& m);
// Total surface area (sum of triangle areas, accumulated in double), in the units of V.
double mesh_area(const Mesh& m);
// Mean length of the face edges of m (each face contributes its three edges; 0 without faces).
double mean_edge_length(const Mesh& m);

// Reads/writes by extension, case-insensitive: .ply (mesh/ply.hpp) or .obj (mesh/obj.hpp).
// Any other extension throws Error(path, "", ...). Writes are atomic (core/atomic_file.hpp).
Mesh read_mesh(const std::string& path);
void write_mesh(const std::string& path, const Mesh& m);

namespace detail {
// validate_mesh without the degenerate-face check, plus comments free of line breaks: what the writers
// need to produce a loadable file
// (marching-cubes output may legitimately hold repeated-index slivers the caller has not cleaned).
void check_mesh_writable(const Mesh& m, const std::string& name);
}  // namespace detail

}  // namespace mneu
