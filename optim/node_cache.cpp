#include <mneu/optim/node_cache.hpp>

#include <algorithm>
#include <cmath>
#include <functional>

#include <mneu/extract/extract.hpp>

namespace mneu::optim {

using Eigen::Index;

const char* to_string(PassKind k) {
  switch (k) {
    case PassKind::Partial: return "partial";
    case PassKind::Scheduled: return "scheduled";
    case PassKind::Drift: return "drift";
    case PassKind::Probe: return "probe";
    case PassKind::Fresh: return "fresh";
  }
  return "?";
}

NodeCache::NodeCache(const Tensorf& nodes, const NodeCacheOptions& opt, const KdTree<float>* target)
    : nodes_(nodes), opt_(opt), near_target_(std::size_t(nodes.rows()), 0), crossing_(std::size_t(nodes.rows()), 0),
      evaluated_(std::size_t(nodes.rows()), 1), last_(std::size_t(nodes.rows()), 1) {
  if (opt.per_node) rate_.assign(std::size_t(nodes.rows()), -1.f), at_pass_.assign(std::size_t(nodes.rows()), 0);
  if (!target) return;
  std::vector<Index> idx;
  std::vector<float> d2;
  target->nearest(nodes, idx, d2);
  for (std::size_t i = 0; i < d2.size(); ++i) near_target_[i] = d2[i] < opt.band * opt.band;
}

// Every node (or, rest_only, those this pass has not evaluated yet); the sign changes found at nodes the
// last pass had not evaluated are missed ones.
std::int64_t NodeCache::full_pass(const NeusModel& model, bool rest_only) {
  const std::size_t n = evaluated_.size();
  std::vector<std::int64_t> list;
  if (rest_only)
    for (std::size_t i = 0; i < n; ++i)
      if (!evaluated_[i]) list.push_back(std::int64_t(i));
  Tensorf P;
  if (rest_only) {
    P.resize(Index(list.size()), 3);
    for (std::size_t j = 0; j < list.size(); ++j) P.row(Index(j)) = nodes_.row(list[j]);
  }
  const std::vector<float> fresh = evaluate_nodes(model, rest_only ? P : nodes_);
  const bool count = !values_.empty();
  values_.resize(n);
  for (std::size_t j = 0; j < fresh.size(); ++j) {
    const std::size_t i = rest_only ? std::size_t(list[j]) : j;
    if (count && !last_[i] && ((fresh[j] < 0) != (values_[i] < 0))) ++missed_;
    if (!rate_.empty()) note_rate(i, fresh[j], count);
    values_[i] = fresh[j];
  }
  std::fill(evaluated_.begin(), evaluated_.end(), char(1));
  drift_ = 0;
  since_full_ = 0;
  ++full_passes_;
  return std::int64_t(fresh.size());
}

float NodeCache::evaluate(const NeusModel& model, const std::vector<std::int64_t>& list, bool* flipped) {
  Tensorf P(Index(list.size()), 3);
  for (std::size_t j = 0; j < list.size(); ++j) P.row(Index(j)) = nodes_.row(list[j]);
  const std::vector<float> v = evaluate_nodes(model, P);
  float change = 0;
  for (std::size_t j = 0; j < list.size(); ++j) {
    const std::size_t i = std::size_t(list[j]);
    change = std::max(change, std::abs(v[j] - values_[i]));
    if ((v[j] < 0) != (values_[i] < 0)) {
      if (flipped) *flipped = true;
      if (!last_[i]) ++missed_;
    }
    if (!rate_.empty()) note_rate(i, v[j], true);
    values_[i] = v[j];
    evaluated_[i] = 1;
  }
  return change;
}

NodePass NodeCache::update(const NeusModel& model) {
  NodePass pass = next_pass(model);
  last_kind_ = pass.kind;
  return pass;
}

NodePass NodeCache::next_pass(const NeusModel& model) {
  NodePass pass;
  ++passes_;
  if (values_.empty() || opt_.refresh_every <= 1 || since_full_ + 1 >= opt_.refresh_every) {
    pass.kind = values_.empty() ? PassKind::Fresh : PassKind::Scheduled;
    last_ = evaluated_;
    pass.evaluated = full_pass(model, false);
    return pass;
  }
  // Right after a full pass the guard called for, the field is racing: the band's nodes, whose choice
  // needs no rate (rates from a racing field's last two evaluations are what made the per-node schedule
  // miss sign changes: 46 on 3 of 8 networks of tests/optim/test_geometry_edit.cpp's fast edit, none
  // with this).
  const bool racing = last_kind_ == PassKind::Drift || last_kind_ == PassKind::Probe;
  if (opt_.per_node && !racing) return per_node_pass(model);
  // The band: the nodes near the target, the last crossing edges' and those within the band of 0.
  return partial_pass(model, [&](std::size_t i) { return near_target_[i] || crossing_[i] || std::abs(values_[i]) < opt_.band; }, false);
}

NodePass NodeCache::partial_pass(const NeusModel& model, const std::function<bool(std::size_t)>& active,
                                 bool probes_in_drift) {
  NodePass pass;
  ++since_full_;
  const std::size_t n = evaluated_.size();
  last_.swap(evaluated_);
  std::vector<std::int64_t> list, kept;
  for (std::size_t i = 0; i < n; ++i) (active(i) ? list : kept).push_back(std::int64_t(i));
  std::fill(evaluated_.begin(), evaluated_.end(), char(0));
  const float change = evaluate(model, list, nullptr);
  const std::vector<std::int64_t> probes = probes_of(kept);
  bool flipped = false;
  const float probe_change = evaluate(model, probes, &flipped);
  drift_ += probes_in_drift ? std::max(change, probe_change) : change;
  pass.drift = std::max(drift_, probe_change);
  pass.evaluated = std::int64_t(list.size() + probes.size());
  if (flipped || (opt_.drift_fraction > 0 && pass.drift >= opt_.drift_fraction * opt_.band)) {
    pass.kind = flipped ? PassKind::Probe : PassKind::Drift;
    pass.evaluated += full_pass(model, true);  // the rest of the nodes, before the mesh is extracted
  }
  return pass;
}

std::vector<std::int64_t> NodeCache::probes_of(const std::vector<std::int64_t>& kept) const {
  std::vector<std::int64_t> probes;
  if (opt_.probes > 0 && !kept.empty()) {
    const std::size_t stride = std::max<std::size_t>(1, kept.size() / std::size_t(opt_.probes));
    for (std::size_t j = passes_ % stride; j < kept.size(); j += stride) probes.push_back(kept[j]);
  }
  return probes;
}

void NodeCache::note_rate(std::size_t i, float v, bool had_value) {
  if (had_value) {
    const std::uint64_t steps = std::max<std::uint64_t>(1, passes_ - at_pass_[i]);
    const float r = std::abs(v - values_[i]) / float(steps);
    rate_[i] = rate_[i] < 0 ? r : std::max(r, 0.5f * rate_[i]);
  }
  at_pass_[i] = passes_;
}

NodePass NodeCache::per_node_pass(const NeusModel& model) {
  const float safety = 1.f / opt_.rate_fraction;
  // The band's guard is kept (probes' changes counted in the drift): a field that moves fast gets its
  // full passes as with the band.
  return partial_pass(
      model,
      [&](std::size_t i) {
        const float a = std::abs(values_[i]);
        if (crossing_[i] || a < opt_.floor) return true;
        // Its own rate, from its last two evaluations, times the steps since; the band while it has none.
        return rate_[i] < 0 ? a < opt_.band : safety * rate_[i] * float(passes_ - at_pass_[i]) >= a;
      },
      true);
}

void NodeCache::mark_crossing(const SparseNodeGrad& g) {
  std::fill(crossing_.begin(), crossing_.end(), char(0));
  for (std::int64_t i : g.node) crossing_[std::size_t(i)] = 1;
}

void NodeCache::audit(const NeusModel& model) {
  last_ = evaluated_;
  full_pass(model, false);
}

void NodeCache::invalidate() {
  values_.clear();
  std::fill(rate_.begin(), rate_.end(), -1.f);
  std::fill(crossing_.begin(), crossing_.end(), char(0));
  std::fill(evaluated_.begin(), evaluated_.end(), char(1));
}

}  // namespace mneu::optim
