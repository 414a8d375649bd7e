#pragma once
// optim/geometry_edit.hpp: propagating a geometry edit of the mesh into the SDF network (paper Sec. 3.4).
//
// Only the SDF network is optimised (colour network, variance and background frozen). For each octree
// depth (coarse to fine, 7, 8, 9 by default) an octree is built from the union of the source and target
// vertices and cut into conforming tets; each iteration evaluates the SDF at its nodes (incrementally:
// see refresh_every), extracts the mesh by marching tets, and minimises
//   L = Chamfer_mean(extracted vertices, target samples) + eikonal_weight * mean((|grad f| - 1)^2)
// (Eikonal at target samples), with Adam (lr 1e-3). dL/dV reaches the network through the node values of
// crossing edges only (extract/extract.hpp). One step at a time: optim/geometry_editor.hpp.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <mneu/field/model.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/optim/edit_grid.hpp>

namespace mneu::optim {

struct GeometryEditOptions {
  std::vector<int> depths{7, 8, 9};
  int iters_per_depth = 100;
  double lr = 1e-3;
  float eikonal_weight = 1e-4f;
  int octree_k = 8;
  int band = 1;
  // The octree of each depth (optim/edit_grid.hpp): dense surface samples, the edited region at full
  // depth, the rest within grid.max_nodes. octree_k, band, root_size and seed here set its fields of
  // those names.
  EditGridOptions grid;
  std::int64_t target_samples = 100000;  // area-uniform samples of the target mesh
  int eikonal_points = 4096;             // target samples per step for the Eikonal term
  float root_size = 2.f;                 // the octree root cube [-1, 1]^3 (NeuS space)
  // Preservation (mneu's addition; preserve_weight = 0 is the paper's loss): the colour network reads the
  // SDF network's features, so an SDF update that keeps the unedited surface in place can still recolour
  // it. This term holds the SDF network's whole output (sdf and features) at the unedited part of the
  // source surface to the source model's:
  //   preserve_weight * [mean_points (f - f0)^2 + mean_points,channels (z - z0)^2]   (f sdf, z feature)
  // at preserve_points per step drawn from the source vertices that lie on the target surface (within
  // 0.1 mean source edge: unchanged) and at least preserve_clearance from every changed vertex (source
  // vertices off the target surface, target vertices off the source surface), each moved along its normal
  // by U(-preserve_band, preserve_band). The clearance leaves the field free where the true SDF of the
  // target differs from the source's within the band (an added part's neighbourhood). And free space:
  // preserve_points / 4 points per step uniform in the root cube outside the box of both meshes (grown
  // by the clearance), where the target has no surface, add mean relu(min(f0, clearance) - f)^2: the
  // field may not grow a floater there (coarse octree cells would not show it to the Chamfer term).
  float preserve_weight = 3.f;
  int preserve_points = 4096;
  float preserve_band = 0.02f;
  float preserve_clearance = 0.05f;
  // Incremental evaluation (DESIGN.md: most nodes keep their sign from step to step; optim/node_cache.hpp).
  // With the band (node_schedule_per_node below picks the other schedule, the default), between full
  // passes a step re-evaluates only the active nodes: those within active_band finest cells
  // of the target samples, those whose last value is within active_band cells of 0, and the nodes of the
  // last step's crossing edges; the rest keep their last value. A step becomes a full pass when the
  // field's measured motion (the largest change of the re-evaluated nodes, summed since the last full
  // pass, and the change at `probes` kept nodes) reaches drift_fraction of the band, or a probe changed
  // sign (drift_fraction 0 and probes 0: no such guard), and at least every refresh_every-th step.
  // missed_sign_changes (GeometryEditReport) counts the nodes found with a changed sign although the
  // step before had not re-evaluated them. refresh_every = 1 evaluates every node at every step (the
  // paper's).
  int refresh_every = 10;
  // node_schedule_per_node (the default since 2026-12-25): instead of the band, each kept node is
  // re-evaluated once its own rate of change times the steps since its evaluation reaches
  // node_rate_fraction of its value (optim/node_cache.hpp, per_node); the crossing edges' nodes and those
  // within one finest cell of 0 at every step; right after a full pass the guard called for, the band's
  // nodes. 0.1: on tests/optim/test_geometry_edit.cpp's young network, 0.5 missed 53 sign changes,
  // 0.25 missed 11, 0.125 one, 0.1 and 0.0625 none (40 % and 43 % of node evaluations). On the geometry
  // edit of the reference network in tools/bench/README.md it evaluated 58 % of the nodes where the band
  // evaluated 78 %, with no sign change missed and the same Chamfer; false: the band.
  bool node_schedule_per_node = true;
  float node_rate_fraction = 0.1f;
  // The backward through the SDF network runs on at most backprop_nodes of the crossing edges' nodes,
  // drawn with probability proportional to |dL/d(node value)| and reweighted (extract/extract.hpp,
  // sample_node_grad): where a step has more, its gradient is an unbiased estimate, not the exact one
  // (like the paper's Chamfer over points sampled from the meshes). The exact backward was about half of
  // a step of the reference architecture at depth 8 (123k crossing nodes); a geometry edit of it
  // (tools/bench/README.md) ended at the same Chamfer with 16384 in 1.47x less geometry time. Grids
  // with fewer crossing nodes (the tests', depths 5 and 6) are exact. 0: every node, always exact
  // (`mneu grad` shows the exact gradient).
  std::int64_t backprop_nodes = 16384;
  float active_band = 3.f;
  float drift_fraction = 0.5f;
  int probes = 256;
  // Step control. A step whose Chamfer loss is above step_back_factor x the lowest of its depth so far
  // for step_back_patience steps in a row, whose loss is not finite, or whose field lost its surface,
  // sends the edit back to its last healthy state (the SDF network and Adam's moments at the last step
  // whose Chamfer was within healthy_factor of that lowest value, or at the depth's start), with the
  // learning rate times lr_factor; the steps since are done again. Each such step back is reported
  // (GeometryEditReport::step_backs); after max_step_backs the edit stops with an Error.
  float step_back_factor = 4.f;
  int step_back_patience = 2;
  float healthy_factor = 1.5f;
  double lr_factor = 0.3;
  int max_step_backs = 8;
  std::uint64_t seed = 0;
};

struct GeometryEditProgress {
  int depth = 0;
  long iter = 0, iters = 0;  // over all depths
  float chamfer = 0, eikonal = 0, preserve = 0;
  std::int64_t nodes = 0, evaluated = 0, vertices = 0;  // evaluated: nodes whose SDF this step computed
  std::string event;  // non-empty when the step control acted at this step: what it did
};

// One step back of the step control.
struct StepBack {
  int depth = 0;
  long iter = 0;     // the step that diverged (over all depths)
  long back_to = 0;  // the step the edit went back to
  std::string reason;
  double lr_before = 0, lr_after = 0;
};

struct GeometryEditReport {
  // The metric: surface Chamfer (optim/metrics.hpp: sampled surface to exact closest point, both ways)
  // between the field's mesh extracted on the finest depth's octree grid and the target mesh.
  double chamfer_before = 0, chamfer_after = 0;
  // The loss's own form (mean Chamfer of the extracted VERTICES against the target samples), which has a
  // floor of about (vertex spacing)^2 / 3 even when the surfaces agree: kept for comparison with the log.
  double vertex_chamfer_before = 0, vertex_chamfer_after = 0;
  std::vector<std::int64_t> nodes_per_depth;
  std::int64_t preserve_anchors = 0;  // unchanged source vertices the preservation term draws from
  // Incremental evaluation: node evaluations over all steps, nodes x steps, and sign changes a full pass
  // found at nodes the step before had not re-evaluated.
  std::int64_t nodes_evaluated = 0, nodes_stepped = 0, missed_sign_changes = 0;
  std::int64_t full_passes = 0, steps = 0;  // steps: all steps taken, those done again included
  // Crossing edges' nodes over all steps, and those the backward ran on (backprop_nodes).
  std::int64_t crossing_nodes = 0, backprop_nodes = 0;
  std::vector<StepBack> step_backs;
  double lr_final = 0;  // the learning rate at the end (lr, times lr_factor per step back)
};

GeometryEditReport geometry_edit(NeusModel& model, const Mesh& source, const Mesh& target,
                                 const GeometryEditOptions& opt,
                                 const std::function<void(const GeometryEditProgress&)>& progress = {});

}  // namespace mneu::optim
