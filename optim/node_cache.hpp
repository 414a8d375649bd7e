#pragma once
// optim/node_cache.hpp: the SDF at the nodes of an edit's tet grid, re-evaluated incrementally.
//
// During a geometry edit most nodes keep their sign from step to step (DESIGN.md). A full pass evaluates
// the SDF at every node; a partial pass only at the active nodes: those within `band` (NeuS units) of
// the target samples, those whose last value is within `band` of 0, and the nodes of the last step's
// crossing edges; the others keep their last value, which is at least `band` away from 0.
//
// A kept value can only have changed sign if the field moved by `band` there since it was computed. So
// a partial pass measures how far the field moves: the largest change of its re-evaluated nodes, summed
// over the partial passes since the last full pass (the drift), and the change of a few kept nodes
// evaluated as probes (a different stride of them each pass). When the drift or a probe's change
// reaches drift_fraction x band, or a probe changed sign, the pass becomes a full pass at once, before
// the mesh is extracted: on a fast-moving field (a network near its initialisation, a large step) full
// passes come as often as the motion needs, on a slow one every refresh_every-th pass at most.
// With per_node, the band gives way to each node's own schedule: a kept node is re-evaluated once its
// own rate of change (from its last two evaluations; the largest of the newest and half the one before)
// times the steps since its evaluation reaches rate_fraction x |its value|; the nodes of the last step's
// crossing edges and those within `floor` of 0 are re-evaluated at every pass, a node without a rate yet
// while within `band` of 0; nothing else (not even the target's neighbourhood, where most of an edit's
// nodes are). A probe's sign change makes it a full pass, and a full pass comes at least every
// refresh_every-th pass: what missed_sign_changes audits. The pass after a full pass the guard called for
// (drift or probe: the field is racing) takes the band's nodes instead.
// missed_sign_changes counts the nodes found with a changed sign (by any pass) that the pass before had
// not re-evaluated: the mesh of that pass used a stale sign there, and may have had a surface too many or
// too few (a node re-evaluated because a crossing edge made it active counts too; a lower bound: a node
// may change sign and back between two evaluations).
#include <cstdint>
#include <functional>
#include <vector>

#include <mneu/core/tensor.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/kdtree.hpp>
#include <mneu/mesh/marching_tets.hpp>

namespace mneu::optim {

struct NodeCacheOptions {
  float band = 0;              // NeuS units
  int refresh_every = 10;      // a full pass at least every refresh_every passes (1: every pass)
  float drift_fraction = 0.5f; // a full pass once the measured motion reaches this fraction of the band (0: never)
  int probes = 256;            // kept nodes evaluated per partial pass as probes of the motion (0: none)
  bool per_node = false;       // each node's own schedule from its rate of change instead of the band (see above)
  float floor = 0;             // per_node: nodes within this of 0 are re-evaluated at every pass (NeuS units)
  float rate_fraction = 0.1f;  // per_node: re-evaluated once rate x steps reaches this fraction of |value|
};

enum class PassKind : std::uint8_t { Partial, Scheduled, Drift, Probe, Fresh };
const char* to_string(PassKind k);  // "partial", "scheduled", "drift", "probe", "fresh"

struct NodePass {
  PassKind kind = PassKind::Partial;
  std::int64_t evaluated = 0;
  float drift = 0;  // the measured motion when the pass was decided (NeuS units)
  bool full() const { return kind != PassKind::Partial; }
};

class NodeCache {
 public:
  // nodes: #N x 3 (NeuS space), kept by reference (it must outlive the cache). target: the target
  // samples, or nullptr when only full passes will run (then no node counts as near the target).
  NodeCache(const Tensorf& nodes, const NodeCacheOptions& opt, const KdTree<float>* target);

  // The values for the network as it is now: a full or a partial pass (see above).
  NodePass update(const NeusModel& model);
  // The nodes of the crossing edges of the mesh extracted from values(): active in the next pass.
  void mark_crossing(const SparseNodeGrad& g);
  // A full pass for the network as it is, counting the sign changes at the nodes the last pass had not
  // evaluated: whether that pass's mesh missed a surface (before the network is put back, invalidate()).
  void audit(const NeusModel& model);
  // Forget every value (the network was put back to an earlier state): the next pass is a fresh full one.
  void invalidate();

  const std::vector<float>& values() const { return values_; }
  std::int64_t size() const { return std::int64_t(evaluated_.size()); }
  std::int64_t missed_sign_changes() const { return missed_; }
  std::int64_t full_passes() const { return full_passes_; }

 private:
  std::int64_t full_pass(const NeusModel& model, bool rest_only);
  // A partial pass: the nodes `active` picks, probes among the rest, the drift guard (the probes' change
  // added to the drift with probes_in_drift, else only bounding this pass's).
  NodePass partial_pass(const NeusModel& model, const std::function<bool(std::size_t)>& active, bool probes_in_drift);
  NodePass per_node_pass(const NeusModel& model);
  NodePass next_pass(const NeusModel& model);
  // per_node: node i's rate of change from its value before (if it had one) and v, now.
  void note_rate(std::size_t i, float v, bool had_value);
  // The kept nodes whose probes are due (every stride-th, from an offset that moves each pass).
  std::vector<std::int64_t> probes_of(const std::vector<std::int64_t>& kept) const;
  // Evaluates the nodes of `list`; returns the largest change of their values.
  float evaluate(const NeusModel& model, const std::vector<std::int64_t>& list, bool* flipped);

  const Tensorf& nodes_;
  NodeCacheOptions opt_;
  std::vector<char> near_target_, crossing_;
  std::vector<char> evaluated_, last_;  // evaluated by this pass, by the pass before
  std::vector<float> values_;
  std::vector<float> rate_;             // per_node: change per pass (NeuS units; -1: not known yet)
  std::vector<std::uint64_t> at_pass_;  // per_node: the pass of the last evaluation
  PassKind last_kind_ = PassKind::Fresh;
  float drift_ = 0;
  int since_full_ = 0;
  std::uint64_t passes_ = 0;
  std::int64_t missed_ = 0, full_passes_ = 0;
};

}  // namespace mneu::optim
