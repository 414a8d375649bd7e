#pragma once
// mesh/kdtree.hpp: nearest neighbours in 3-D point sets, a thin owner of a nanoflann k-d tree.
//
// The tree keeps its own copy of the points (P #P x 3, float or double), so it can outlive the tensor it
// was built from and be reused across steps (the fixed target of an edit). nanoflann stays out of this
// header. Queries are read-only and safe from many threads at once; the batch query runs in fixed
// chunks (core/parallel.hpp), so its result never depends on the thread count. Ties between equidistant
// points are broken by the tree's traversal order, which is fixed for a given point set.
#include <cstdint>
#include <memory>
#include <utility>
#include <vector>

#include <mneu/core/tensor.hpp>

namespace mneu {

template <class S>
class KdTree {
 public:
  KdTree();
  // P #P x 3 with finite coordinates (throws Error otherwise; `what` names the set in the message).
  explicit KdTree(Tensor<S> P, const char* what = "points");
  ~KdTree();
  KdTree(KdTree&&) noexcept;  // a moved-from tree is empty
  KdTree& operator=(KdTree&&) noexcept;
  KdTree(const KdTree&) = delete;
  KdTree& operator=(const KdTree&) = delete;

  Eigen::Index size() const;
  const Tensor<S>& points() const;  // #P x 3, the copy the tree indexes

  // Up to k nearest points of q (3 coordinates), nearest first: writes indices and squared distances,
  // returns how many were found (min(k, size())).
  int knn(const S* q, int k, Eigen::Index* idx, S* d2) const;
  // The nearest point of each row of Q (#Q x 3): idx[i] and its squared distance d2[i]. Parallel over
  // fixed chunks of rows; throws Error on an empty tree or a non-finite query.
  void nearest(const Tensor<S>& Q, std::vector<Eigen::Index>& idx, std::vector<S>& d2) const;
  // The same for every point of another tree (results indexed like queries.points()), visited in that
  // tree's leaf order: neighbouring queries then walk the same branches, 2-3x faster than a random row
  // order on 200k points. The answers are the same as nearest(queries.points(), ...).
  void nearest(const KdTree& queries, std::vector<Eigen::Index>& idx, std::vector<S>& d2) const;
  // All points within distance r of q (|p - q| < r, r a distance, not squared), nearest first, as
  // (index, squared distance).
  std::vector<std::pair<Eigen::Index, S>> radius(const S* q, S r) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

extern template class KdTree<float>;
extern template class KdTree<double>;

}  // namespace mneu
