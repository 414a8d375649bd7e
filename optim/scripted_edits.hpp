#pragma once
// optim/scripted_edits.hpp: the four demonstration edits (add, remove, deform, paint) made by script
// on a mesh of the built-in scene (field/scene.hpp), standing in for a user in Blender: what the demo, the tests and `mneu bench edit`
// run. Input: a source mesh extracted from a model of the scene (NeuS space). Output: the edited target
// mesh and what changed.
//
//   Add     a sphere (radius add_radius) attached to the top of the body, sunk add_sink into it, merged
//           as an extra component: the source faces inside the new sphere and the sphere faces inside the
//           source surface (sign of the closest source facet) are dropped, so the target is the surface
//           of the union (two open pieces meeting along a seam of about one edge length), not two
//           interpenetrating closed shells whose hidden parts no SDF could match.
//   Remove  the knob: the source faces whose centroid is within remove_reach of the knob sphere (or
//           inside it) and more than remove_above_body outside the body sphere, of them the largest
//           connected set, are deleted, and the hole this leaves in the body is CLOSED with a fan
//           around the loop's centroid projected onto the body sphere. So on a model whose knob is
//           only a bump (a young field) the bump is what goes, in one piece; until 2026-12-22 the rule
//           was "closer to the knob sphere than to the body sphere", which on such a bump picked
//           scattered faces where the two distances cross (on the torch script's checkpoint 168 faces
//           in two pieces, six holes, where this rule takes 449 in one). Closed because
//           the Chamfer term compares target samples with the extracted surface in both directions:
//           with the hole left open, the body surface the field must grow there would have no target
//           samples and would be pulled toward the hole's rim (a weak but wrong pull, as large as the
//           hole's radius ~0.07); the fan's flatness error (the cap's sagitta, ~0.01) is far smaller.
//   Deform  the top of the body pulled up by deform_height along +z, with the smooth falloff
//           (1 - (rho/deform_radius)^2)^2 of the distance rho to the body's top point; topology unchanged.
//   Paint   a horizontal stripe |z - paint_z| <= paint_half_width on the body (vertices closer to the
//           body sphere than to any other primitive) painted paint_rgb; geometry unchanged. Needs a
//           source mesh with colours (Error otherwise).
// Target colours: the source's where it has colours (the added sphere gets add_rgb; fan centres the
// mean of their loop), none otherwise (Paint excepted). Deterministic.
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include <mneu/core/tensor.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu::optim {

enum class ScriptedEditKind { Add, Remove, Deform, Paint };
const char* to_string(ScriptedEditKind k);                  // "add", "remove", "deform", "paint"
ScriptedEditKind scripted_edit_kind(const std::string& name);  // the inverse; Error on anything else
inline constexpr ScriptedEditKind kAllScriptedEdits[] = {ScriptedEditKind::Add, ScriptedEditKind::Remove,
                                                         ScriptedEditKind::Deform, ScriptedEditKind::Paint};

struct ScriptedEditOptions {
  // The scene's parts (field/scene.hpp defaults).
  Eigen::Vector3d body_centre{0, 0, 0.05};
  double body_radius = 0.35;
  Eigen::Vector3d knob_centre{-0.15, -0.15, 0.40};
  double knob_radius = 0.10;
  // Add.
  Eigen::Vector3d add_direction{0.5, 0.4, 0.75};  // from the body centre (normalised)
  double add_radius = 0.09, add_sink = 0.05;
  Eigen::Vector3f add_rgb{0.85f, 0.3f, 0.2f};
  // Remove.
  double remove_reach = 0.05;
  double remove_above_body = 0.01;  // the body's own faces (on its sphere, to the fit's error) stay
  // Deform.
  double deform_height = 0.08, deform_radius = 0.2;
  // Paint.
  double paint_z = 0.22, paint_half_width = 0.05;
  Eigen::Vector3f paint_rgb{0.9f, 0.8f, 0.1f};
};

struct ScriptedEdit {
  ScriptedEditKind kind = ScriptedEditKind::Add;
  Mesh target;                        // the edited mesh, NeuS space
  bool geometry = true;               // false for Paint (geometry unchanged)
  std::vector<std::uint8_t> changed;  // #target V: 1 where added, moved or painted
  std::vector<std::uint8_t> painted;  // #target V: 1 where painted (Paint only)
  std::vector<std::uint8_t> removed;  // #source V: 1 where removed or moved
  Tensorf region;                     // changed target vertices and removed/moved source vertices (M x 3)
  std::string description;            // one line: what was done and how many vertices
};

// source: a valid mesh with faces (NeuS space). Throws Error when the edit finds nothing to act on (e.g.
// no knob vertices to remove, no body vertices in the stripe) or Paint gets a mesh without colours.
ScriptedEdit make_scripted_edit(const Mesh& source, ScriptedEditKind kind, const ScriptedEditOptions& opt = {});

// A unit-free icosphere (subdivided icosahedron, `level` >= 0 subdivisions) of radius r at c,
// counter-clockwise seen from outside.
Mesh icosphere(const Eigen::Vector3d& c, double r, int level);

}  // namespace mneu::optim
