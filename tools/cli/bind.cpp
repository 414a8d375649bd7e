#include "bind.hpp"

#include <mneu/core/error.hpp>
#include "options.hpp"

namespace mneu::cli {

void bind_sampler(CLI::App& sub, Sampler& s, const std::string& group) {
  opt_enum(sub, "--sampler", s, {{"fast", Sampler::fast}, {"exact", Sampler::exact}},
           "fast: samples placed on the surface bound's grid, the networks evaluated only where a sample can matter; "
           "exact: NeuS's renderer bit for bit")
      .group(group);
}

void bind_ray_samples(CLI::App& sub, RenderOptions& ro, const std::string& group) {
  opt(sub, "--samples", ro.n_samples, "uniform samples per ray (NeuS: 64)").min(2).group(group);
  opt(sub, "--importance", ro.n_importance, "up-sampled samples per ray, spread over the up-sampling steps (NeuS: 64)")
      .min(0).group(group);
  opt(sub, "--up-steps", ro.up_sample_steps, "up-sampling steps (NeuS: 4); --importance must be a multiple of it")
      .min(1).group(group);
  flag(sub, "--white", ro.white_background, "white background (colour += 1 - weight sum)").group(group);
}

void bind_fast_importance(CLI::App& sub, int& n, const std::string& group) {
  opt(sub, "--fast-importance", n,
      "the fast sampler's up-sampled samples on a ray whose render on its grid they do not change (0: NeuS's 64 on "
      "every ray; 32 is about 1.4x faster on a sharp field, a little less exact); a multiple of the up-sampling steps")
      .min(0).group(group);
}

void bind_render(CLI::App& sub, RenderOptions& ro, const std::string& group) {
  bind_sampler(sub, ro.sampler, group);
  bind_ray_samples(sub, ro, group);
  opt(sub, "--outside", ro.n_outside, "background NeRF samples per ray (-1: 32 if the model has one, else 0)")
      .min(0).allow("-1").group(group);
}

void check_render(const RenderOptions& ro) {
  if (ro.n_importance % ro.up_sample_steps != 0)
    throw UsageError("--importance (" + std::to_string(ro.n_importance) + ") must be a multiple of --up-steps (" +
                     std::to_string(ro.up_sample_steps) + ")");
  check_fast_importance(ro);
}

void check_fast_importance(const RenderOptions& ro) {
  if (ro.fast_importance % ro.up_sample_steps != 0)
    throw UsageError("--fast-importance (" + std::to_string(ro.fast_importance) +
                     ") must be a multiple of the up-sampling steps (--up-steps, " + std::to_string(ro.up_sample_steps) + ")");
}

void bind_train(CLI::App& sub, optim::TrainOptions& to, bool checkpoints) {
  const std::string g = "Training";
  opt(sub, "--iters", to.iters, "training iterations in all (learning rate: linear warm-up, then cosine to 5%)").min(1).group(g);
  opt(sub, "--batch-rays", to.batch_rays, "rays per batch, from one image").min(1).group(g);
  opt(sub, "--lr", to.lr, "Adam learning rate (peak)").above(0).group(g);
  opt(sub, "--eikonal", to.eikonal_weight, "Eikonal loss weight (NeuS: 0.1)").min(0).group(g);
  opt(sub, "--mask-weight", to.mask_weight, "mask loss weight where the dataset has masks (NeuS: 0.1)").min(0).group(g);
  if (checkpoints) {
    opt(sub, "--checkpoint-every", to.checkpoint_every, "write the model every N iterations (0: at the end)").min(0).group(g);
    opt(sub, "--stop-after", to.stop_after, "stop after this iteration, writing its checkpoint (continue with --resume)")
        .min(1).allow("-1").group(g);
  }
  bind_sampler(sub, to.render.sampler, "Training rays");
  bind_ray_samples(sub, to.render, "Training rays");
}

namespace {
// The edit octree's refinement and budget, wherever the fields live.
void octree_fields(CLI::App& sub, int& k, int& band, std::int64_t& max_nodes, const std::string& group) {
  opt(sub, "--octree-k", k, "a cell holding at least K surface samples splits").min(1).group(group);
  opt(sub, "--octree-band", band, "rings of full-depth cells around the cells holding surface samples").min(0).group(group);
  opt(sub, "--max-nodes", max_nodes, "octree node budget (per depth): the edited region keeps the full depth, the rest "
      "of the surface is refined less until the tree fits (0: none)").min(0).group(group);
}
}  // namespace

void bind_octree(CLI::App& sub, optim::EditGridOptions& go, const std::string& group) {
  octree_fields(sub, go.octree_k, go.band, go.max_nodes, group);
}

void bind_geometry_octree(CLI::App& sub, optim::GeometryEditOptions& eo, const std::string& group) {
  octree_fields(sub, eo.octree_k, eo.band, eo.grid.max_nodes, group);
}

void bind_geometry_loss(CLI::App& sub, optim::GeometryEditOptions& eo, const std::string& group) {
  opt(sub, "--target-samples", eo.target_samples, "area-uniform samples of the target the Chamfer term reaches for "
      "(0: the target's vertices)").min(0).group(group);
  opt(sub, "--eikonal", eo.eikonal_weight, "Eikonal loss weight (the paper's 1e-4)").min(0).group(group);
  opt(sub, "--eikonal-points", eo.eikonal_points, "target samples per step of the Eikonal term").min(1).group(group);
  opt(sub, "--preserve", eo.preserve_weight, "weight holding the SDF network's output (sdf, features) at the unedited "
      "surface to the source model's, so its colours stay (0: the paper's loss; zero, with zero gradient, at the "
      "first step)").min(0).group(group);
  opt(sub, "--preserve-clearance", eo.preserve_clearance, "--preserve holds only surface farther than this from every "
      "changed vertex (NeuS units)").min(0).group(group);
}

void bind_geometry_edit(CLI::App& sub, optim::GeometryEditOptions& eo, const std::string& group) {
  opt(sub, "--octree-depths", eo.depths, "octree depths, coarse to fine").list().range(1, 12).group(group);
  opt(sub, "--iters-per-depth", eo.iters_per_depth, "Adam steps at each octree depth").min(1).group(group);
  opt(sub, "--lr", eo.lr, "Adam learning rate (the paper's 1e-3)").above(0).group(group);
  opt(sub, "--refresh-every", eo.refresh_every, "evaluate every octree node every N steps, between them only nodes near "
      "the surface and the target (1: every node every step)").min(1).group(group);
  opt_enum(sub, "--node-schedule", eo.node_schedule_per_node, {{"band", false}, {"per-node", true}},
           "between full passes re-evaluate the nodes near the surface and the target (band) or each node once the "
           "field's measured rate of change times the steps since its evaluation reaches a tenth of its value (per-node)")
      .group(group);
  opt(sub, "--backprop-nodes", eo.backprop_nodes, "a step's backward through the SDF network on at most this many "
      "crossing-edge nodes, drawn by |gradient| and reweighted: an unbiased estimate of the gradient where a step has "
      "more (0: every node, exact)").min(0).group(group);
  bind_geometry_loss(sub, eo, group);
  bind_geometry_octree(sub, eo, group);
}

void bind_colour_loss(CLI::App& sub, optim::ColourEditOptions& co, const std::string& group) {
  opt(sub, "--pairs", co.max_pairs, "colour: at most this many visible (vertex, camera) pairs supervise the edit (its "
      "cache; painted pairs first)").min(1).group(group);
  opt(sub, "--aug-cameras", co.aug_cameras, "colour: augmentation cameras around the painted vertices").min(0).group(group);
  opt(sub, "--color-batch", co.batch, "colour: (vertex, camera) pairs per step").min(1).group(group);
  opt(sub, "--color-weight", co.loss_weight, "colour: loss weight").min(0).group(group);
  opt_enum(sub, "--color-loss", co.loss, {{"pair", optim::ColourLoss::Pair}, {"vertex", optim::ColourLoss::Vertex}},
           "colour: L2 per (vertex, camera) pair (pair) or on vertex colours, the mean of a vertex's pairs (vertex, the "
           "paper's)")
      .group(group);
  opt_enum(sub, "--unpainted-targets", co.keep_unpainted_renders, {{"render", true}, {"vertex", false}},
           "colour: unpainted vertices are held to the model's own renders (render) or to their vertex colours "
           "(vertex, the paper's)")
      .group(group);
}

void bind_colour_edit(CLI::App& sub, optim::ColourEditOptions& co, const std::string& group) {
  opt(sub, "--color-iters", co.iters, "colour: iterations").min(0).group(group);
  opt(sub, "--color-lr", co.lr, "colour: Adam learning rate").above(0).group(group);
  bind_colour_loss(sub, co, group);
  bind_fast_importance(sub, co.render.fast_importance, group);
}

void bind_edit_match(CLI::App& sub, EditMatchOptions& mo, const std::string& group) {
  opt(sub, "--color-tol", mo.color_tol, "a target vertex whose colour differs from the source's by more than this in "
      "some channel is painted (0.01 for subtle or global recolours)").min(0).group(group);
}

void bind_edit_views(CLI::App& sub, int& views, const std::string& group) {
  opt(sub, "--views", views, "colour: cameras on a sphere of radius 2.5 (plus --aug-cameras around the painted "
      "vertices)").min(1).group(group);
}

void bind_highres(CLI::App& sub, HighresOptions& ho) {
  opt(sub, "--threshold", ho.threshold, "the level set extracted (sdf > threshold is outside)");
  opt(sub, "--coarse-step", ho.coarse_step,
      "without --full: fine cells per coarse cell of the band search (0: 4 up to res 1024, 8 above)")
      .range(0, 64);
}

void bind_colour_extraction(CLI::App& sub, ColourExtractionOptions& co, const std::string& group) {
  bind_sampler(sub, co.render.sampler, group);
  bind_fast_importance(sub, co.render.fast_importance, group);
  opt(sub, "--depth-tol", co.eps, "depth test: a vertex is seen when within this of the rendered depth (NeuS units)")
      .above(0).group(group);
}

void bind_motion(CLI::App& sub, MotionOptions& mo, const std::string& group) {
  opt(sub, "--shell", mo.shell, "warp shell width, NeuS units (0: 6 mean edge lengths)").min(0).group(group);
  opt(sub, "--neighbours", mo.neighbours, "vertices per moving-least-squares fit").range(4, 64).group(group);
}

}  // namespace mneu::cli
