#pragma once
// optim/node_cache.hpp: the SDF at the nodes of an edit's tet grid, re-evaluated incrementally.
//
// During a geometry edit most nodes keep their sign from step to step (DESIGN.md). A full pass evaluates
// the SDF at every node; a partial pass only at the active nodes: those within `band` (NeuS units) of
// the target samples, those whose last value is within `band` of 0, and the nodes of the last step's
// crossing edges; the others keep their last value. Each full pass counts the nodes whose sign it
// changed although the step before had not re-evaluated them (missed_sign_changes): a surface the
// partial passes did not see.
#include <cstdint>
#include <vector>

#include <mneu/core/tensor.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/kdtree.hpp>
#include <mneu/mesh/marching_tets.hpp>

namespace mneu::optim {

class NodeCache {
 public:
  // nodes: #N x 3 (NeuS space), kept by reference (it must outlive the cache). target: the target
  // samples, or nullptr when only full passes will run (then no node counts as near the target).
  NodeCache(const Tensorf& nodes, float band, const KdTree<float>* target);

  // Evaluates the SDF at every node (full) or at the active ones; returns how many it evaluated.
  std::int64_t update(const NeusModel& model, bool full);
  // The nodes of the crossing edges of the mesh extracted from values(): active in the next pass.
  void mark_crossing(const SparseNodeGrad& g);

  const std::vector<float>& values() const { return values_; }
  std::int64_t size() const { return std::int64_t(active_.size()); }
  std::int64_t missed_sign_changes() const { return missed_; }

 private:
  const Tensorf& nodes_;
  float band_;
  std::vector<char> near_target_, crossing_, active_;
  std::vector<float> values_;
  std::int64_t missed_ = 0;
};

}  // namespace mneu::optim
