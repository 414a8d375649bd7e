#pragma once
// tools/cli/bind.hpp: command-line options bound to the library's option structs, one helper per
// struct. Each registers the struct's fields (their current values are the defaults --help shows, so a
// default-constructed struct gives the library's defaults, never a copy of them) with their help and
// bounds; a new library option is one line here and appears in every command that binds the struct.
//
//   RenderOptions ro;                  // the library's defaults
//   bind_render(sub, ro);              // --samples --importance --up-steps --outside --white
//   ... after parsing: check_render(ro) for what spans two options.
#include <CLI/CLI.hpp>
#include <string>

#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/highres.hpp>
#include <mneu/extract/motion.hpp>
#include <mneu/field/render.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/optim/edit_grid.hpp>
#include <mneu/optim/colour_edit.hpp>
#include <mneu/optim/geometry_edit.hpp>
#include <mneu/optim/train.hpp>

namespace mneu::cli {

// The renderer's sampler (field/render.hpp: Sampler): --sampler fast|exact.
void bind_sampler(CLI::App& sub, Sampler& s, const std::string& group = "Rendering");

// Samples along a ray (field/render.hpp): --samples, --importance, --up-steps, and --white.
void bind_ray_samples(CLI::App& sub, RenderOptions& ro, const std::string& group = "Rendering");

// NeuS's renderer (field/render.hpp): the sampler, the samples along a ray, background samples.
void bind_render(CLI::App& sub, RenderOptions& ro, const std::string& group = "Rendering");
// The rules that span options (UsageError): --importance a multiple of --up-steps.
void check_render(const RenderOptions& ro);
// --fast-importance: RenderOptions::fast_importance (render, extract --colors, the colour edit's renders and cache).
void bind_fast_importance(CLI::App& sub, int& n, const std::string& group = "Rendering");
// --fast-importance against the up-sampling steps (part of check_render; extract's colours alone).
void check_fast_importance(const RenderOptions& ro);

// Training (optim/train.hpp): iterations, rays per batch, learning rate, loss weights, checkpoints (when
// `checkpoints`), and the training render's sampling (bind_render on to.render).
void bind_train(CLI::App& sub, optim::TrainOptions& to, bool checkpoints = true);

// The edit's octree (optim/edit_grid.hpp): --octree-k, --octree-band and --max-nodes (the depth is the
// command's).
void bind_octree(CLI::App& sub, optim::EditGridOptions& go, const std::string& group = "Octree");

// The geometry edit's octree at one depth (optim/geometry_edit.hpp: octree_k, band, grid.max_nodes): the
// same three options as bind_octree; the depths are the command's (edit: a schedule, grad: one).
void bind_geometry_octree(CLI::App& sub, optim::GeometryEditOptions& eo, const std::string& group = "Geometry");

// The geometry edit's loss at a step: --target-samples, --eikonal, --eikonal-points, --preserve,
// --preserve-clearance (what `edit` and `grad` share: grad's step is the edit's).
void bind_geometry_loss(CLI::App& sub, optim::GeometryEditOptions& eo, const std::string& group = "Geometry");

// The geometry edit (optim/geometry_edit.hpp): octree depths, iterations per depth, Adam's rate,
// incremental evaluation, then bind_geometry_loss and bind_geometry_octree.
void bind_geometry_edit(CLI::App& sub, optim::GeometryEditOptions& eo, const std::string& group = "Geometry");

// The colour edit's loss at a step (optim/colour_edit.hpp): the supervising pairs (--pairs, --aug-cameras),
// the batch, the loss's form and weight and the targets of unpainted vertices (what `edit` and `grad`
// share).
void bind_colour_loss(CLI::App& sub, optim::ColourEditOptions& co, const std::string& group = "Colour");

// The colour edit (optim/colour_edit.hpp): iterations, Adam's rate, then bind_colour_loss.
void bind_colour_edit(CLI::App& sub, optim::ColourEditOptions& co, const std::string& group = "Colour");

// What an edit counts as painted (mesh/edit_match.hpp): --color-tol.
void bind_edit_match(CLI::App& sub, EditMatchOptions& mo, const std::string& group = "Colour");

// The colour edit's cameras on a sphere (optim/edit.hpp: edit_sphere_cameras): --views.
void bind_edit_views(CLI::App& sub, int& views, const std::string& group = "Colour");

// Extraction in bounded memory (extract/highres.hpp): --coarse-step, --threshold.
void bind_highres(CLI::App& sub, HighresOptions& ho);

// Vertex colours by volume rendering (extract/colour_extraction.hpp): --depth-tol.
void bind_colour_extraction(CLI::App& sub, ColourExtractionOptions& co, const std::string& group = "Colours");

// The motion warp (extract/motion.hpp): --shell, --neighbours.
void bind_motion(CLI::App& sub, MotionOptions& mo, const std::string& group = "Warp");

}  // namespace mneu::cli
