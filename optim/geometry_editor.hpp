#pragma once
// optim/geometry_editor.hpp: the geometry edit one step at a time (paper Sec. 3.4), with the state a
// step carries to the next: the octree grid of the current depth, its node cache (optim/node_cache.hpp),
// Adam's moments, the preservation term's source model and the iteration count that keys the random
// draws. geometry_edit (geometry_edit.hpp) is a loop over it; `mneu grad` shows one step of it.
//
// One step on the grid of depth L:
//   1. the SDF at the grid's nodes (every node, or the active ones between full passes),
//   2. marching tets: the extracted vertices V (topology outside autodiff),
//   3. L = Chamfer_mean(V, target samples) + eikonal_weight * Eikonal(target samples)
//          + preserve_weight * preservation (optim/preserve_term.hpp),
//   4. dL/dV -> the node values of crossing edges -> the SDF network (extract/extract.hpp), the other
//      terms by the tape; then one Adam update of the SDF network.
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <mneu/autodiff/var.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/octree/octree.hpp>
#include <mneu/optim/geometry_edit.hpp>

namespace mneu::optim {

// The tet grid an edit runs on at one octree depth: optim/edit_grid.hpp's (dense surface samples of
// both meshes, the edited region at full depth, the rest within opt.grid.max_nodes), with opt's
// octree_k, band, root_size and seed. Every grid of an edit comes from here. source may be empty (the
// target alone refines it).
EditGrid edit_grid(const Mesh& source, const Mesh& target, int depth, const GeometryEditOptions& opt);
// The edit grid's options that opt sets (its grid, with octree_k, band, root_size and seed).
EditGridOptions grid_options(const GeometryEditOptions& opt);

// What one step computed.
struct GeometryStep {
  int depth = 0;
  long iter = 0;                                  // 0-based, over all depths
  float chamfer = 0, eikonal = 0, preserve = 0;   // the terms, unweighted
  float loss = 0;                                 // chamfer + eikonal_weight eikonal + preserve_weight preserve
  bool full_pass = false;                         // every node was evaluated
  std::string event;                              // the step control went back (what it did), no update
  std::int64_t nodes = 0, evaluated = 0;
  std::int64_t backprop_nodes = 0;                // nodes the backward ran on (GeometryEditOptions::backprop_nodes)
  MarchingTetsResult mesh;                        // the extracted mesh (NeuS space)
  Tensorf dV;                                     // dChamfer/dV, #V x 3
  std::vector<Tensorf> grads;                     // dL/dtheta, one per GeometryEditor::params()
};

class GeometryEditor {
 public:
  // Checks the meshes (valid; the target inside the root cube) and options; source may be empty (no
  // preservation term, the octree from the target alone). Only the SDF network trains while the editor
  // lives. Builds the finest depth's grid (the one measure() uses).
  GeometryEditor(NeusModel& model, const Mesh& source, const Mesh& target, const GeometryEditOptions& opt);
  ~GeometryEditor();
  GeometryEditor(const GeometryEditor&) = delete;
  GeometryEditor& operator=(const GeometryEditor&) = delete;

  // Moves to the grid of `depth` (a fresh node cache; the first step there is a full pass). The state
  // as it is becomes the step control's healthy state.
  void set_depth(int depth);
  // One step. With update, a step that diverges (GeometryEditOptions, step control) puts the network
  // and Adam back at the last healthy state with a smaller learning rate and returns with `event` set
  // (depth_step() goes back too); an Error after max_step_backs. update = false computes the same terms
  // and gradients but leaves the network, Adam and the counters as they were: the next step is this step
  // again (what `mneu grad` shows); a failure is then an Error.
  GeometryStep step(bool update = true);
  // Steps done at the current depth (those undone by a step back not counted).
  int depth_step() const;
  // (surface Chamfer to the target, vertex Chamfer to its samples) of the field's mesh on the finest grid.
  std::pair<double, double> measure() const;
  // The report so far (counters and nodes per depth; Chamfer before/after are the caller's).
  GeometryEditReport report() const;
  const EditGrid& grid() const;
  const std::vector<ad::Var<float>>& params() const;  // the SDF network's, in gradient order
  // Throws Error when a parameter of the SDF network is not finite.
  void check_parameters() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mneu::optim
