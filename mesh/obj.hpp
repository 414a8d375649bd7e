#pragma once
// mesh/obj.hpp: Wavefront OBJ meshes with the `v x y z r g b` vertex-colour extension.
//
// Reading: faces (with their i, i/j, i//k, i/j/k and negative relative indices) are parsed by
// tinyobjloader (Debian ships it compiled: libtinyobjloader, real_t = float); polygons become a fan
// (0, i, i+1), keeping their orientation. The `v` lines are parsed here too, for three reasons:
// tinyobjloader reads a missing colour as white (1,1,1), so "no colours" could not be told apart from a
// white mesh; it reads unparsable numbers (and "nan") as 0 silently; and its number parser is not
// correctly rounded. So: a `v` line holds 3 (x y z), 4 (x y z w, w ignored) or 6 (x y z r g b)
// numbers; the mesh has colours (alpha 1) only when every `v` line has 6. Non-numeric tokens, NaN/Inf
// coordinates, faces with fewer than 3 or more than 255 corners (tinyobjloader's limit), index 0 and
// indices out of range are errors: Error(path, "line N" or "face j", ...). `l`, `p`, `vt`, `vn`,
// groups and materials are ignored (`mtllib` files are not opened). The comment lines before the
// first statement land in Mesh::comments (without the '#' and one following space).
//
// Writing: the comments as `# ...` lines, `v x y z` (shortest text that reads back to the same float,
// so positions survive a round trip bit for bit) followed by ` r g b` with 6 decimals when coloured
// (alpha and Mesh::scalars are not representable in OBJ and are dropped), then `f a b c`, 1-based.
// The file is written atomically (core/atomic_file.hpp).
//
// Axes: no axis change happens here; coordinates are read and written raw. Blender's OBJ exporter
// (default forward -Z, up Y) writes Blender's (x, y, z) as (x, z, -y): y and z swapped, the new z
// negated. A mesh exported from Blender as OBJ therefore differs from its PLY export by that rotation;
// callers that mix sources must undo it (see tests/data/meshes/README.md).
#include <string>
#include <string_view>

#include <mneu/mesh/mesh.hpp>

namespace mneu {

Mesh read_obj(const std::string& path);
// Parses OBJ text held in memory; `name` is what errors call the file.
Mesh parse_obj(std::string_view text, const std::string& name);

// Throws Error if m is not writable (see detail::check_mesh_writable) or a comment holds a line break.
void write_obj(const std::string& path, const Mesh& m);

}  // namespace mneu
