#include <mneu/optim/node_cache.hpp>

#include <algorithm>
#include <cmath>

#include <mneu/extract/extract.hpp>

namespace mneu::optim {

using Eigen::Index;

NodeCache::NodeCache(const Tensorf& nodes, float band, const KdTree<float>* target)
    : nodes_(nodes), band_(band), near_target_(std::size_t(nodes.rows()), 0), crossing_(std::size_t(nodes.rows()), 0),
      active_(std::size_t(nodes.rows()), 1) {
  if (!target) return;
  std::vector<Index> idx;
  std::vector<float> d2;
  target->nearest(nodes, idx, d2);
  for (std::size_t i = 0; i < d2.size(); ++i) near_target_[i] = d2[i] < band * band;
}

std::int64_t NodeCache::update(const NeusModel& model, bool full) {
  const std::size_t n = active_.size();
  if (full || values_.empty()) {
    std::vector<float> fresh = evaluate_nodes(model, nodes_);
    for (std::size_t i = 0; i < values_.size(); ++i)
      if (!active_[i] && ((fresh[i] < 0) != (values_[i] < 0))) ++missed_;
    values_ = std::move(fresh);
    std::fill(active_.begin(), active_.end(), char(1));
    return std::int64_t(n);
  }
  std::vector<std::int64_t> list;
  for (std::size_t i = 0; i < n; ++i) {
    active_[i] = near_target_[i] || crossing_[i] || std::abs(values_[i]) < band_;
    if (active_[i]) list.push_back(std::int64_t(i));
  }
  Tensorf P(Index(list.size()), 3);
  for (std::size_t j = 0; j < list.size(); ++j) P.row(Index(j)) = nodes_.row(list[j]);
  const std::vector<float> v = evaluate_nodes(model, P);
  for (std::size_t j = 0; j < list.size(); ++j) values_[std::size_t(list[j])] = v[j];
  return std::int64_t(list.size());
}

void NodeCache::mark_crossing(const SparseNodeGrad& g) {
  std::fill(crossing_.begin(), crossing_.end(), char(0));
  for (std::int64_t i : g.node) crossing_[std::size_t(i)] = 1;
}

}  // namespace mneu::optim
