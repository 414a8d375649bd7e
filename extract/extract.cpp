#include <mneu/extract/extract.hpp>

#include <algorithm>
#include <cmath>
#include <functional>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/extract/coarse_cells.hpp>

namespace mneu {

namespace {
constexpr std::int64_t kEvalChunk = 1 << 18;  // points per inference call (each call is itself parallel)
}

std::vector<float> evaluate_grid(const NeusModel& model, const RegularGrid& g) {
  validate_grid(g);
  const std::int64_t n = g.num_nodes();
  std::vector<float> values(static_cast<std::size_t>(n));
  Tensorf pts;
  for (std::int64_t b = 0; b < n; b += kEvalChunk) {
    const std::int64_t e = std::min(n, b + kEvalChunk);
    pts.resize(e - b, 3);
    grid_positions(g, b, e, pts.data());
    const SdfValues v = model.sdf_infer(pts, false, false);
    std::copy(v.sdf.data(), v.sdf.data() + (e - b), values.begin() + b);
  }
  return values;
}

namespace {
std::int64_t fine_node(int n, int i, int j, int k) { return (std::int64_t(i) * n + j) * n + k; }

// Evaluates the fine nodes listed in idx into values, marking them known.
void evaluate_listed(const NeusModel& model, const RegularGrid& g, const std::vector<std::int64_t>& idx,
                     std::vector<float>& values, std::vector<std::uint8_t>& known) {
  for (std::size_t b = 0; b < idx.size(); b += std::size_t(kEvalChunk)) {
    const std::size_t e = std::min(idx.size(), b + std::size_t(kEvalChunk));
    Tensorf pts(Eigen::Index(e - b), 3);
    for (std::size_t t = b; t < e; ++t) pts.row(Eigen::Index(t - b)) = g.node(idx[t]).transpose();
    const SdfValues v = model.sdf_infer(pts, false, false);
    for (std::size_t t = b; t < e; ++t) {
      values[std::size_t(idx[t])] = v.sdf(Eigen::Index(t - b), 0);
      known[std::size_t(idx[t])] = 1;
    }
  }
}

// The fine nodes of the active coarse cells not known yet (cell by cell in a fixed order), marked queued.
std::vector<std::int64_t> queue_active_cells(const RegularGrid& g, const std::vector<int>& cc, float band,
                                             const std::vector<float>& values, std::vector<std::uint8_t>& known,
                                             BandStats& st) {
  const int n = g.n, C = int(cc.size());
  const Eigen::Vector3f cell = (g.bmax - g.bmin) / float(n - 1);
  std::vector<std::int64_t> idx;
  for (int a = 0; a + 1 < C; ++a)
    for (int b = 0; b + 1 < C; ++b)
      for (int c = 0; c + 1 < C; ++c) {
        ++st.cells;
        const auto corner = [&](int q) {
          return values[std::size_t(fine_node(n, cc[a + (q >> 2 & 1)], cc[b + (q >> 1 & 1)], cc[c + (q & 1)]))];
        };
        if (!coarse_cell_active(cc, a, b, c, cell, band, corner)) continue;
        ++st.active_cells;
        for (int i = cc[a]; i <= cc[a + 1]; ++i)
          for (int j = cc[b]; j <= cc[b + 1]; ++j)
            for (int k = cc[c]; k <= cc[c + 1]; ++k) {
              const std::int64_t f = fine_node(n, i, j, k);
              if (!known[std::size_t(f)]) {
                known[std::size_t(f)] = 2;  // queued
                idx.push_back(f);
              }
            }
      }
  return idx;
}

// The nodes not known: trilinear interpolation in their coarse cell.
void interpolate_unknown(int n, const std::vector<int>& cc, std::vector<float>& values,
                         const std::vector<std::uint8_t>& known) {
  const int C = int(cc.size());
  std::vector<int> cell_of(n);
  for (int a = 0; a + 1 < C; ++a)
    for (int i = cc[a]; i <= cc[a + 1]; ++i) cell_of[i] = a;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k) {
        const std::int64_t f = fine_node(n, i, j, k);
        if (known[std::size_t(f)]) continue;
        const int a = cell_of[i], b = cell_of[j], c = cell_of[k];
        const float u = float(i - cc[a]) / float(cc[a + 1] - cc[a]), v = float(j - cc[b]) / float(cc[b + 1] - cc[b]),
                    w = float(k - cc[c]) / float(cc[c + 1] - cc[c]);
        float acc = 0;
        for (int q = 0; q < 8; ++q) {
          const float wq = ((q >> 2 & 1) ? u : 1 - u) * ((q >> 1 & 1) ? v : 1 - v) * ((q & 1) ? w : 1 - w);
          acc += wq * values[std::size_t(fine_node(n, cc[a + (q >> 2 & 1)], cc[b + (q >> 1 & 1)], cc[c + (q & 1)]))];
        }
        values[std::size_t(f)] = acc;
      }
}
}  // namespace

std::vector<float> evaluate_grid_banded(const NeusModel& model, const RegularGrid& g, int stride, float band,
                                        BandStats* stats) {
  validate_grid(g);
  if (stride < 1) throw Error("evaluate_grid_banded: stride must be >= 1");
  const int n = g.n;
  const std::vector<int> cc = coarse_axis(n, stride);
  std::vector<float> values(static_cast<std::size_t>(g.num_nodes()));
  std::vector<std::uint8_t> known(values.size(), 0);
  // The coarse nodes, then the fine nodes of the active cells, then the rest by interpolation.
  std::vector<std::int64_t> idx;
  for (int a : cc)
    for (int b : cc)
      for (int c : cc) idx.push_back(fine_node(n, a, b, c));
  evaluate_listed(model, g, idx, values, known);
  BandStats st;
  st.coarse_nodes = std::int64_t(idx.size());
  st.total_nodes = g.num_nodes();
  idx = queue_active_cells(g, cc, band, values, known, st);
  evaluate_listed(model, g, idx, values, known);
  st.fine_evaluated = std::int64_t(idx.size());
  interpolate_unknown(n, cc, values, known);
  if (stats) *stats = st;
  return values;
}

Mesh grid_surface(const NeusModel& model, int res) {
  const RegularGrid g = make_grid(res, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const std::vector<float> values = evaluate_grid(model, g);
  const MarchingTetsResult r = marching_tets(g, values.data(), 0.f);
  Mesh m;
  m.V = r.V;
  m.F = r.F;
  return m;
}

std::vector<float> evaluate_nodes(const NeusModel& model, const Tensorf& nodes) {
  if (nodes.cols() != 3) throw Error("evaluate_nodes: nodes must be #nodes x 3");
  std::vector<float> values(static_cast<std::size_t>(nodes.rows()));
  for (Eigen::Index b = 0; b < nodes.rows(); b += kEvalChunk) {
    const Eigen::Index m = std::min<Eigen::Index>(kEvalChunk, nodes.rows() - b);
    const SdfValues v = model.sdf_infer(nodes.middleRows(b, m), false, false);
    std::copy(v.sdf.data(), v.sdf.data() + m, values.begin() + b);
  }
  return values;
}

void backprop_nodes(const NeusModel& model, const SparseNodeGrad& g,
                    const std::function<Eigen::Vector3f(std::int64_t)>& position, std::int64_t chunk) {
  using namespace ad;
  const std::int64_t n = std::int64_t(g.node.size());
  for (std::int64_t b = 0; b < n; b += chunk) {
    const std::int64_t m = std::min(chunk, n - b);
    Tensorf P(m, 3), G(m, 1);
    for (std::int64_t i = 0; i < m; ++i) {
      P.row(i) = position(g.node[std::size_t(b + i)]).transpose();
      G(i, 0) = g.grad[std::size_t(b + i)];
    }
    // sum_i grad_i * sdf(p_i): its gradient with respect to the parameters is the chain rule's last step.
    const SdfOutput so = model.sdf_forward(constant(P), false, false);
    backward(sum(mul(so.sdf, constant(G))));
  }
}

SparseNodeGrad sample_node_grad(const SparseNodeGrad& g, std::int64_t budget, Random& rng) {
  if (budget < 1) throw Error("sample_node_grad: the budget must be >= 1, got " + std::to_string(budget));
  std::vector<double> a;  // |g_n| of the nonzero entries, descending
  for (float v : g.grad)
    if (v != 0.f) a.push_back(std::abs(double(v)));
  const std::size_t nz = a.size(), K = std::size_t(budget);
  if (nz <= K) return g;
  std::sort(a.begin(), a.end(), std::greater<>());
  // The first m entries are capped at p = 1 and the rest get c |g| with c = (K - m) / (their sum): the
  // smallest m with c a[m] <= 1 (m = K - 1 at the latest, where c a[m] <= 1 holds as a[m] is the largest
  // of the rest).
  std::vector<double> tail(nz + 1, 0.0);
  for (std::size_t i = nz; i-- > 0;) tail[i] = tail[i + 1] + a[i];
  std::size_t m = 0;
  while (m + 1 < K && double(K - m) * a[m] > tail[m]) ++m;
  const double c = double(K - m) / tail[m];
  SparseNodeGrad out;
  out.node.reserve(K);
  out.grad.reserve(K);
  double cum = rng.uniform();
  for (std::size_t i = 0; i < g.node.size(); ++i) {
    if (g.grad[i] == 0.f) continue;
    const double p = std::min(1.0, c * std::abs(double(g.grad[i])));
    const double before = cum;
    cum += p;
    if (std::floor(cum) > std::floor(before)) {
      out.node.push_back(g.node[i]);
      out.grad.push_back(float(double(g.grad[i]) / p));
    }
  }
  return out;
}

}  // namespace mneu
