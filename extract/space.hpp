#pragma once
// extract/space.hpp: meshes in the scene's world or in NeuS space, and in z-up or y-up axes.
//
// A model's scale_mat maps NeuS space (the object inside the unit sphere) to world:
// x_world = scale_mat * [x_neus; 1]. The scene's world is taken to be z-up (Blender's convention; Blender's
// PLY import keeps the file's axes, so a z-up PLY shows upright). A file is written in one of two axis
// conventions:
//   up z (default): file = world (no change);
//   up y:           file = R_y * world, R_y = [[1, 0, 0], [0, 0, 1], [0, -1, 0]],
//                   i.e. x' = x, y' = z, z' = -y: a rotation by -90 degrees about the x axis (what y-up
//                   tools such as Blender's OBJ import expect: they rotate y-up files by +90 deg about x).
// In general: x_file = R_up * T_space * [x_neus; 1] with T_space = scale_mat ("world") or identity ("neus").
// mneu records both in PLY/OBJ comments: "mneu space world|neus", "mneu scale_mat m00 m01 ... m33"
// (row-major), "mneu up z|y"; reading takes them back, so an export-edit-import round trip needs no manual
// step. A mesh without an "mneu up" comment is z-up; without an "mneu space" comment it is in NeuS space.
#include <string>

#include <Eigen/Core>

#include <mneu/field/model.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu {

// The axis convention of a mesh file. FromFile: what the mesh's "mneu up" comment says (z without one).
enum class UpAxis { FromFile, Z, Y };
// The coordinates of a mesh file. FromFile: what the mesh's "mneu space" comment says (neus without one).
enum class MeshSpaceSel { FromFile, World, Neus };

// "z" -> Z, "y" -> Y, "" or "file" -> FromFile; anything else throws Error(what, "", ...).
UpAxis parse_up_axis(const std::string& s, const std::string& what = "--up");

// "world" -> World, "neus" -> Neus, "" or "file" -> FromFile; anything else throws Error(what, "", ...).
MeshSpaceSel parse_space_sel(const std::string& s, const std::string& what = "--space");

// A mesh edited in another tool from `reference` (a mesh mneu wrote): Blender's and MeshLab's exporters
// drop comments, so where `edited` records no space (no "mneu space" comment) it takes the reference's
// space and scale_mat comments, and where it records no "mneu up" it takes the reference's. A mesh with
// its own comments keeps them.
void inherit_frame(Mesh& edited, const Mesh& reference);

// The rotation from z-up world axes to the file's axes (identity for Z; R_y above for Y), as a 4 x 4.
// Z or Y only (FromFile throws).
Eigen::Matrix4d up_rotation(UpAxis up);

// Applies x -> T [x; 1] to the vertices (normals are not stored).
void transform_mesh(Mesh& m, const Eigen::Matrix4d& T);
// Replaces any mneu space comments by ones naming `space` ("world" or "neus") and scale_mat.
void tag_space(Mesh& m, const std::string& space, const Eigen::Matrix4d& scale_mat);
// Replaces any "mneu up" comment by "mneu up z" or "mneu up y" (Z or Y only).
void tag_up(Mesh& m, UpAxis up);
// "world", "neus", or "" when the mesh carries no mneu space comment; Error(name, "comment '...'", ...)
// for any other word.
std::string mesh_space(const Mesh& m, const std::string& name);
// The mesh's "mneu up" comment: Z or Y, Z when it has none; Error(name, "comment '...'", ...) for any
// other value.
UpAxis mesh_up(const Mesh& m, const std::string& name);

// Brings a mesh read from `name` into NeuS space. First the axes: a y-up mesh (its comment, or `up`
// when that is not FromFile) is rotated back by R_y^T. Then the space (its comment, or `space` when not
// FromFile): a "world" mesh is mapped by the inverse of its own recorded scale_mat (or `model_scale_mat`
// when it records none, or when `space` overrides the comment); "neus" and untagged meshes are kept.
void to_neus_space(Mesh& m, const Eigen::Matrix4d& model_scale_mat, const std::string& name,
                   UpAxis up = UpAxis::FromFile, MeshSpaceSel space = MeshSpaceSel::FromFile);

// The one rule every command uses to read a user's mesh: read_mesh(path), to_neus_space with the
// model's scale_mat and the overrides, validate_mesh(require_faces). The result is in NeuS space.
Mesh read_user_mesh(const std::string& path, const NeusModel& model, UpAxis up = UpAxis::FromFile,
                    MeshSpaceSel space = MeshSpaceSel::FromFile, bool require_faces = true);
Mesh read_user_mesh(const std::string& path, const Eigen::Matrix4d& model_scale_mat, UpAxis up = UpAxis::FromFile,
                    MeshSpaceSel space = MeshSpaceSel::FromFile, bool require_faces = true);

// Writes the mesh's NeuS-space vertices in the chosen frame: x_file = R_up * T_space * [x; 1], and
// records space, scale_mat and up in its comments (space "world" or "neus", up Z or Y).
void to_file_frame(Mesh& m, const std::string& space, const Eigen::Matrix4d& scale_mat, UpAxis up);
// The matrix R_up * T_space of to_file_frame.
Eigen::Matrix4d file_frame(const std::string& space, const Eigen::Matrix4d& scale_mat, UpAxis up);

}  // namespace mneu
