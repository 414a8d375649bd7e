#pragma once
// mesh/ply.hpp: PLY meshes, read and written here (no PLY library), hardened against hostile files.
//
// Reading accepts ascii, binary_little_endian and binary_big_endian; every scalar type (char uchar short
// ushort int uint float double, and the int8..float64 aliases); any integer list count and index types.
//  - vertex: x y z (required; any numeric type, stored as float), nx ny nz (skipped), colour red green
//    blue [alpha] (or r g b [a]) as uchar (/255), ushort (/65535) or float/double (as stored); every other
//    float/double scalar property goes to Mesh::scalars by name; other properties are skipped.
//  - face: the list `vertex_indices` (or `vertex_index`); polygons of 3..1000 corners become a fan
//    (0,i,i+1), which keeps their orientation. Other face properties are skipped.
//  - other elements are skipped, list properties included; `comment` and `obj_info` lines both land in
//    Mesh::comments (write_ply writes them all back as `comment`).
//  - a file without a face element reads as a point set (0 faces).
// Every read is bounds-checked, and the header's element counts are compared with what the rest of the
// file can hold before anything is allocated. Bad input throws Error(path, "byte N" (binary) or
// "line N" (ascii or header), what was found and what was expected). Degenerate faces (a repeated index)
// are kept: validate_mesh rejects them where a consumer needs clean triangles.
//
// Writing produces exactly what MeshLab writes: binary_little_endian 1.0, the comments, `element vertex N`
// with float x y z, then uchar red green blue alpha (round(clamp(c,0,1)*255)) when coloured, then one
// `property float <name>` per scalar; `element face M` with `property list uchar int vertex_indices`.
// The file is written atomically (core/atomic_file.hpp).
#include <string>
#include <string_view>

#include <mneu/mesh/mesh.hpp>

namespace mneu {

Mesh read_ply(const std::string& path);
// Parses PLY bytes held in memory; `name` is what errors call the file.
Mesh parse_ply(std::string_view bytes, const std::string& name);

// Throws Error if m is not writable (see detail::check_mesh_writable), a comment holds a line break, or a
// scalar name is empty, holds whitespace, repeats, or collides with x y z nx ny nz red green blue alpha
// r g b a (it would not read back as a scalar).
void write_ply(const std::string& path, const Mesh& m);

}  // namespace mneu
