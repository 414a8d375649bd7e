#include <mneu/mesh/kdtree.hpp>

#include <cmath>
#include <string>

#include <nanoflann.hpp>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu {

namespace {

constexpr std::size_t kQueryChunk = 1024;  // rows per task of a batch query (fixed: determinism)
constexpr std::size_t kLeafSize = 12;      // nanoflann leaf size (its default is 10); not tuned

// nanoflann's dataset interface over a row-major #P x 3 tensor.
template <class S>
struct Cloud {
  const Tensor<S>* P = nullptr;
  std::size_t kdtree_get_point_count() const { return std::size_t(P->rows()); }
  S kdtree_get_pt(std::size_t i, std::size_t d) const { return (*P)(Eigen::Index(i), Eigen::Index(d)); }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const { return false; }
};

template <class S>
void check_points(const Tensor<S>& P, const char* what) {
  if (P.rows() > 0 && P.cols() != 3)
    throw Error(what, "", "expected #P x 3 points, got " + std::to_string(P.rows()) + " x " + std::to_string(P.cols()));
  for (Eigen::Index i = 0; i < P.rows(); ++i)
    if (!std::isfinite(P(i, 0)) || !std::isfinite(P(i, 1)) || !std::isfinite(P(i, 2)))
      throw Error(what, "row " + std::to_string(i), "non-finite coordinate");
}

}  // namespace

template <class S>
struct KdTree<S>::Impl {
  using Index = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<S, Cloud<S>, S>, Cloud<S>, 3,
                                                    std::uint32_t>;
  Tensor<S> P;
  Cloud<S> cloud;
  std::unique_ptr<Index> index;
};

template <class S>
KdTree<S>::KdTree() : impl_(std::make_unique<Impl>()) {
  impl_->P.resize(0, 3);
  impl_->cloud.P = &impl_->P;
}

template <class S>
KdTree<S>::KdTree(Tensor<S> P, const char* what) : impl_(std::make_unique<Impl>()) {
  check_points(P, what);
  if (P.rows() > Eigen::Index(UINT32_MAX)) throw Error(what, "", "more than 2^32 points");
  impl_->P = std::move(P);
  if (impl_->P.rows() == 0) impl_->P.resize(0, 3);
  impl_->cloud.P = &impl_->P;
  if (impl_->P.rows() > 0)
    impl_->index = std::make_unique<typename Impl::Index>(3, impl_->cloud,
                                                          nanoflann::KDTreeSingleIndexAdaptorParams(kLeafSize));
}

template <class S>
KdTree<S>::~KdTree() = default;
template <class S>
KdTree<S>::KdTree(KdTree&&) noexcept = default;
template <class S>
KdTree<S>& KdTree<S>::operator=(KdTree&&) noexcept = default;

template <class S>
Eigen::Index KdTree<S>::size() const { return impl_ ? impl_->P.rows() : 0; }
template <class S>
const Tensor<S>& KdTree<S>::points() const {
  static const Tensor<S> empty(0, 3);
  return impl_ ? impl_->P : empty;
}

template <class S>
int KdTree<S>::knn(const S* q, int k, Eigen::Index* idx, S* d2) const {
  if (!impl_ || !impl_->index || k <= 0) return 0;
  const std::size_t kk = std::min<std::size_t>(std::size_t(k), std::size_t(size()));
  std::vector<std::uint32_t> ii(kk);
  nanoflann::KNNResultSet<S, std::uint32_t, std::size_t> rs(kk);
  rs.init(ii.data(), d2);
  impl_->index->findNeighbors(rs, q, nanoflann::SearchParams());
  const int found = int(rs.size());
  for (int j = 0; j < found; ++j) idx[j] = Eigen::Index(ii[std::size_t(j)]);
  return found;
}

namespace {

// One nearest-neighbour query; false for a non-finite query point.
template <class Index, class S>
bool nearest_one(const Index& index, const S* q, Eigen::Index& i, S& d2) {
  if (!std::isfinite(q[0]) || !std::isfinite(q[1]) || !std::isfinite(q[2])) return false;
  std::uint32_t j = 0;
  S d = 0;
  nanoflann::KNNResultSet<S, std::uint32_t, std::size_t> rs(1);
  rs.init(&j, &d);
  index.findNeighbors(rs, q, nanoflann::SearchParams());
  i = Eigen::Index(j);
  d2 = d;
  return true;
}

}  // namespace

template <class S>
void KdTree<S>::nearest(const Tensor<S>& Q, std::vector<Eigen::Index>& idx, std::vector<S>& d2) const {
  if (!impl_ || !impl_->index) throw Error("KdTree::nearest", "", "the tree holds no points");
  if (Q.rows() > 0 && Q.cols() != 3)
    throw Error("KdTree::nearest", "", "expected #Q x 3 queries, got " + std::to_string(Q.rows()) + " x " +
                                           std::to_string(Q.cols()));
  const std::size_t n = std::size_t(Q.rows());
  idx.assign(n, -1);
  d2.assign(n, S(0));
  parallel_chunks(n, kQueryChunk, [&](std::size_t b, std::size_t e, std::size_t) {
    for (std::size_t i = b; i < e; ++i) nearest_one(*impl_->index, Q.data() + 3 * i, idx[i], d2[i]);
  });
  for (std::size_t i = 0; i < n; ++i)
    if (idx[i] < 0) throw Error("KdTree::nearest", "query row " + std::to_string(i), "non-finite coordinate");
}

template <class S>
void KdTree<S>::nearest(const KdTree& queries, std::vector<Eigen::Index>& idx, std::vector<S>& d2) const {
  if (!impl_ || !impl_->index) throw Error("KdTree::nearest", "", "the tree holds no points");
  const std::size_t n = std::size_t(queries.size());
  idx.assign(n, -1);
  d2.assign(n, S(0));
  if (n == 0) return;
  const Tensor<S>& Q = queries.impl_->P;
  const std::vector<std::uint32_t>& order = queries.impl_->index->vAcc;  // leaf order after buildIndex
  parallel_chunks(n, kQueryChunk, [&](std::size_t b, std::size_t e, std::size_t) {
    for (std::size_t k = b; k < e; ++k) {
      const std::size_t i = order[k];
      nearest_one(*impl_->index, Q.data() + 3 * i, idx[i], d2[i]);  // tree points are finite
    }
  });
}

template <class S>
std::vector<std::pair<Eigen::Index, S>> KdTree<S>::radius(const S* q, S r) const {
  std::vector<std::pair<Eigen::Index, S>> out;
  if (!impl_ || !impl_->index || !(r > 0)) return out;
  std::vector<std::pair<std::uint32_t, S>> found;
  impl_->index->radiusSearch(q, r * r, found, nanoflann::SearchParams(32, 0.f, true));
  out.reserve(found.size());
  for (const auto& [i, d] : found) out.emplace_back(Eigen::Index(i), d);
  return out;
}

template class KdTree<float>;
template class KdTree<double>;

}  // namespace mneu
