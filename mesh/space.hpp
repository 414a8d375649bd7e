#pragma once
// mesh/space.hpp: meshes in the scene's world or in NeuS space. A model's scale_mat maps NeuS space (the
// object inside the unit sphere) to world: x_world = scale_mat * [x_neus; 1]. mneu writes the space and
// the transform into PLY comments ("mneu space world", "mneu scale_mat m00 m01 ... m33", row-major), and
// reads a mesh back into NeuS space from them, so an export-edit-import round trip needs no manual step.
#include <string>

#include <Eigen/Core>

#include "mesh/mesh.hpp"

namespace mneu {

// Applies x -> T [x; 1] to the vertices (normals are not stored).
void transform_mesh(Mesh& m, const Eigen::Matrix4d& T);
// Replaces any mneu space comments by ones naming `space` ("world" or "neus") and scale_mat.
void tag_space(Mesh& m, const std::string& space, const Eigen::Matrix4d& scale_mat);
// "world", "neus", or "" when the mesh carries no mneu space comment; Error for any other word.
std::string mesh_space(const Mesh& m, const std::string& name);
// Brings a mesh read from `name` into NeuS space: a "world" mesh is mapped by the inverse of its own
// recorded scale_mat (or `model_scale_mat` when it records none); "neus" and untagged meshes are kept.
void to_neus_space(Mesh& m, const Eigen::Matrix4d& model_scale_mat, const std::string& name);

}  // namespace mneu
