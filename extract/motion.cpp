// extract/motion.cpp: the motion warp of extract/motion.hpp (MLS affine fit, shell blend, ghost test) and the
// signed distance to a triangle mesh it relies on.
#include <mneu/extract/motion.hpp>

#include <algorithm>
#include <array>
#include <limits>
#include <cmath>
#include <unordered_map>

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/mesh/closest_point.hpp>
#include <mneu/mesh/kdtree.hpp>

namespace mneu {

using Eigen::Index;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

std::string face_str(const FaceMat& F, Index f) {
  return "(" + std::to_string(F(f, 0)) + ", " + std::to_string(F(f, 1)) + ", " + std::to_string(F(f, 2)) + ")";
}

Vector3d row3(const Tensorf& V, Index i) { return Vector3d(V(i, 0), V(i, 1), V(i, 2)); }

// Unit area-weighted vertex normals in double (rotate with the mesh; zero where faces cancel).
std::vector<Vector3d> unit_vertex_normals(const Mesh& m) {
  std::vector<Vector3d> n(std::size_t(m.V.rows()), Vector3d::Zero());
  for (Index f = 0; f < m.F.rows(); ++f) {
    const Vector3d a = row3(m.V, m.F(f, 0)), b = row3(m.V, m.F(f, 1)), c = row3(m.V, m.F(f, 2));
    const Vector3d fn = (b - a).cross(c - a);
    for (int e = 0; e < 3; ++e) n[std::size_t(m.F(f, e))] += fn;
  }
  for (auto& v : n)
    if (v.norm() > 0) v.normalize();
  return n;
}

}  // namespace

void check_same_topology(const Mesh& source, const Mesh& posed, const std::string& sn, const std::string& pn) {
  validate_mesh(source, sn);
  validate_mesh(posed, pn);
  if (source.V.rows() != posed.V.rows())
    throw Error(pn, "mesh", "has " + std::to_string(posed.V.rows()) + " vertices but " + sn + " has " +
                                std::to_string(source.V.rows()) + " (a posed mesh must keep the source's vertices and faces)");
  if (source.F.rows() != posed.F.rows())
    throw Error(pn, "mesh", "has " + std::to_string(posed.F.rows()) + " faces but " + sn + " has " +
                                std::to_string(source.F.rows()) + " (a posed mesh must keep the source's vertices and faces)");
  for (Index f = 0; f < source.F.rows(); ++f)
    if (source.F.row(f) != posed.F.row(f))
      throw Error(pn, "face " + std::to_string(f),
                  "is " + face_str(posed.F, f) + " but " + face_str(source.F, f) + " in " + sn +
                      " (same topology expected: export with the vertex order kept)");
}

// ---- signed distance ----

struct MeshDistance::Impl {
  Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> V;
  FaceMat F;
  std::vector<Vector3d> face_n;             // unit face normals
  std::vector<Vector3d> vertex_n;           // angle-weighted pseudonormals
  std::vector<std::array<Vector3d, 3>> edge_n;  // per face: edges ab, bc, ca: sum of the adjacent faces' normals
  std::vector<std::int32_t> vf_off, vf;     // vertex -> faces (CSR)
  KdTree<double> tree;
  int candidates = 16;
};

MeshDistance::MeshDistance(const Mesh& m, int candidates) : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  d.candidates = std::max(1, candidates);
  const Index nv = m.V.rows(), nf = m.F.rows();
  d.V = m.V.cast<double>();
  d.F = m.F;
  d.face_n.resize(std::size_t(nf));
  d.vertex_n.assign(std::size_t(nv), Vector3d::Zero());
  std::unordered_map<std::uint64_t, Vector3d> edges;
  auto key = [&](std::int64_t a, std::int64_t b) { return std::uint64_t(std::min(a, b)) * std::uint64_t(nv) + std::uint64_t(std::max(a, b)); };
  for (Index f = 0; f < nf; ++f) {
    const Vector3d p[3] = {d.V.row(d.F(f, 0)), d.V.row(d.F(f, 1)), d.V.row(d.F(f, 2))};
    Vector3d n = (p[1] - p[0]).cross(p[2] - p[0]);
    n = n.norm() > 0 ? Vector3d(n.normalized()) : Vector3d::Zero();
    d.face_n[std::size_t(f)] = n;
    for (int e = 0; e < 3; ++e) {
      const Vector3d u = p[(e + 1) % 3] - p[e], v = p[(e + 2) % 3] - p[e];
      const double nu = u.norm(), nv2 = v.norm();
      const double ang = nu > 0 && nv2 > 0 ? std::acos(std::clamp(u.dot(v) / (nu * nv2), -1.0, 1.0)) : 0.0;
      d.vertex_n[std::size_t(d.F(f, e))] += ang * n;
      // try_emplace with an explicit zero: operator[] would value-initialise an Eigen vector, which
      // leaves it uninitialised (the edge pseudonormals then summed onto garbage).
      edges.try_emplace(key(d.F(f, e), d.F(f, (e + 1) % 3)), Vector3d::Zero()).first->second += n;
    }
  }
  d.edge_n.resize(std::size_t(nf));
  for (Index f = 0; f < nf; ++f)
    for (int e = 0; e < 3; ++e) d.edge_n[std::size_t(f)][std::size_t(e)] = edges.at(key(d.F(f, e), d.F(f, (e + 1) % 3)));
  d.vf_off.assign(std::size_t(nv) + 1, 0);
  for (Index f = 0; f < nf; ++f)
    for (int e = 0; e < 3; ++e) ++d.vf_off[std::size_t(d.F(f, e)) + 1];
  for (Index i = 0; i < nv; ++i) d.vf_off[std::size_t(i) + 1] += d.vf_off[std::size_t(i)];
  d.vf.resize(std::size_t(nf) * 3);
  std::vector<std::int32_t> fill(d.vf_off.begin(), d.vf_off.end() - 1);
  for (Index f = 0; f < nf; ++f)
    for (int e = 0; e < 3; ++e) d.vf[std::size_t(fill[std::size_t(d.F(f, e))]++)] = std::int32_t(f);
  d.tree = KdTree<double>(Tensor<double>(d.V), "mesh vertices");
}

MeshDistance::~MeshDistance() = default;
MeshDistance::MeshDistance(MeshDistance&&) noexcept = default;
MeshDistance& MeshDistance::operator=(MeshDistance&&) noexcept = default;

double MeshDistance::signed_distance(const Vector3d& x, Vector3d* grad) const {
  const Impl& d = *impl_;
  Index idx[64];
  double d2[64];
  const int n = d.tree.knn(x.data(), std::min(d.candidates, 64), idx, d2);
  std::int32_t cand[64 * 12];
  int nc = 0;
  for (int k = 0; k < n; ++k)
    for (std::int32_t j = d.vf_off[std::size_t(idx[k])]; j < d.vf_off[std::size_t(idx[k]) + 1] && nc < 64 * 12; ++j)
      cand[nc++] = d.vf[std::size_t(j)];
  std::sort(cand, cand + nc);
  nc = int(std::unique(cand, cand + nc) - cand);
  double best = std::numeric_limits<double>::infinity();
  Vector3d q = x, pn = Vector3d::UnitZ();
  for (int c = 0; c < nc; ++c) {
    const std::int32_t f = cand[c];
    const Vector3d a = d.V.row(d.F(f, 0)), b = d.V.row(d.F(f, 1)), c3 = d.V.row(d.F(f, 2));
    const TrianglePoint tp = closest_point_on_triangle(x, a, b, c3);
    const Vector3d qc = tp.point(a, b, c3);
    const int feat = tp.feature;
    const double dist2 = (x - qc).squaredNorm();
    if (dist2 < best) {
      best = dist2;
      q = qc;
      if (feat == 0) pn = d.face_n[std::size_t(f)];
      else if (feat <= 3) pn = d.edge_n[std::size_t(f)][std::size_t(feat - 1)];
      else pn = d.vertex_n[std::size_t(d.F(f, feat - 4))];
    }
  }
  if (nc == 0) {  // isolated vertices only: distance to the nearest one, unsigned
    if (grad) grad->setZero();
    return n > 0 ? std::sqrt(d2[0]) : 0.0;
  }
  const double dist = std::sqrt(best);
  const Vector3d dx = x - q;
  const double sgn = dx.dot(pn) < 0 ? -1.0 : 1.0;
  if (grad) *grad = dist > 0 ? Vector3d(sgn * dx / dist) : (pn.norm() > 0 ? Vector3d(pn.normalized()) : Vector3d::Zero());
  return sgn * dist;
}

// ---- the warp ----

struct MotionWarp::Impl {
  std::vector<Vector3d> P, S;  // posed and source vertex positions
  KdTree<double> tree;         // over P
  MeshDistance posed, source;
  std::vector<Vector3d> NP, NS;  // unit area-weighted vertex normals, posed and source
  Matrix3d Ag = Matrix3d::Identity();  // least-squares linear part of the whole pose (posed -> source)
  bool affine = false;                 // the pose is an affine map of the whole mesh (to rounding)
  Matrix3d P0 = Matrix3d::Identity();  // the prior of the tiny isotropic term: Ag if affine, else I
  Eigen::AlignedBox3d posed_box, source_box;  // vertex bounding boxes
  int K = 16;
  double eps = 1e-3;
  double rho = 0;  // the ghost test applies beyond this distance from the posed surface
  Impl(const Mesh& s, const Mesh& p) : posed(p, 4), source(s, 4) {}
};

MotionWarp::MotionWarp(const Mesh& source, const Mesh& posed, const MotionOptions& opt, const std::string& sn,
                       const std::string& pn) {
  check_same_topology(source, posed, sn, pn);
  if (opt.neighbours < 4 || opt.neighbours > 64) throw Error("motion: neighbours must be in [4, 64]");
  if (!(opt.shell >= 0) || !std::isfinite(opt.shell)) throw Error("motion: the shell width must be finite and >= 0");
  if (!(opt.regularise > 0) || !std::isfinite(opt.regularise)) throw Error("motion: regularise must be > 0");
  impl_ = std::make_unique<Impl>(source, posed);
  Impl& d = *impl_;
  d.K = opt.neighbours;
  d.eps = opt.regularise;
  const Index n = source.V.rows();
  d.P.resize(std::size_t(n));
  d.S.resize(std::size_t(n));
  for (Index i = 0; i < n; ++i) {
    d.P[std::size_t(i)] = row3(posed.V, i);
    d.S[std::size_t(i)] = row3(source.V, i);
  }
  d.tree = KdTree<double>(Tensor<double>(posed.V.cast<double>()), "posed vertices");
  // Global affine fit posed -> source (centred normal equations): is the whole pose affine?
  Vector3d pc = Vector3d::Zero(), sc = Vector3d::Zero();
  for (Index i = 0; i < n; ++i) pc += d.P[std::size_t(i)], sc += d.S[std::size_t(i)];
  pc /= double(n);
  sc /= double(n);
  Matrix3d Cpp = Matrix3d::Zero(), Csp = Matrix3d::Zero();
  for (Index i = 0; i < n; ++i) {
    const Vector3d a = d.P[std::size_t(i)] - pc, b = d.S[std::size_t(i)] - sc;
    Cpp += a * a.transpose();
    Csp += b * a.transpose();
  }
  Eigen::FullPivLU<Matrix3d> lu(Cpp);
  lu.setThreshold(1e-10);
  if (lu.rank() == 3) {  // a planar point set keeps the identity
    d.Ag = Csp * lu.inverse();
    double res = 0, ext = 0;
    for (Index i = 0; i < n; ++i) {
      res += (d.Ag * (d.P[std::size_t(i)] - pc) + sc - d.S[std::size_t(i)]).squaredNorm();
      ext = std::max(ext, (d.S[std::size_t(i)] - sc).norm());
    }
    // Float coordinates of an affinely posed mesh agree with the fit to ~1e-7 of the size.
    d.affine = std::sqrt(res / double(n)) <= 1e-6 * ext;
    if (d.affine) d.P0 = d.Ag;
  }
  for (Index i = 0; i < n; ++i) d.posed_box.extend(d.P[std::size_t(i)]), d.source_box.extend(d.S[std::size_t(i)]);
  const double edge = mean_edge_length(source);
  double disp = 0;
  for (Index i = 0; i < n; ++i) disp = std::max(disp, (d.P[std::size_t(i)] - d.S[std::size_t(i)]).norm());
  // An affine pose is reproduced exactly by the MLS map everywhere, so its shell may be as wide as the
  // motion needs; any other pose keeps a thin shell around the surface it moves.
  shell_ = opt.shell > 0 ? opt.shell : d.affine ? std::max(6.0 * edge, 4.0 * disp) : 6.0 * edge;
  if (!(edge > 0)) throw Error(sn, "mesh", "all edges have zero length: cannot size the motion shell");
  d.rho = std::min(2.0 * edge, 0.25 * shell_);
  d.NP = unit_vertex_normals(posed);
  d.NS = unit_vertex_normals(source);
}

MotionWarp::~MotionWarp() = default;

const MeshDistance& MotionWarp::posed_distance() const { return impl_->posed; }
const MeshDistance& MotionWarp::source_distance() const { return impl_->source; }

Vector3d MotionWarp::mls(const Vector3d& x, Matrix3d* J) const {
  const Impl& d = *impl_;
  Index idx[64];
  double d2[64];
  const int n = d.tree.knn(x.data(), d.K, idx, d2);
  const double h2 = std::max(d2[n - 1], 1e-300);
  const Vector3d pK = d.P[std::size_t(idx[n - 1])];
  double w[64], u[64];
  double W = 0;
  for (int i = 0; i < n; ++i) {
    u[i] = d2[i] / h2;
    const double t = 1.0 - u[i];
    w[i] = t > 0 ? t * t * t : 0.0;
    W += w[i];
  }
  bool uniform = false;
  if (!(W > 1e-12)) {  // every neighbour at the same distance: uniform weights (a measure-zero set)
    uniform = true;
    for (int i = 0; i < n; ++i) w[i] = 1.0;
    W = double(n);
  }
  Vector3d pc = Vector3d::Zero(), sc = Vector3d::Zero(), nb = Vector3d::Zero(), mb = Vector3d::Zero();
  for (int i = 0; i < n; ++i) {
    const std::size_t v = std::size_t(idx[i]);
    pc += w[i] * d.P[v], sc += w[i] * d.S[v], nb += w[i] * d.NP[v], mb += w[i] * d.NS[v];
  }
  pc /= W, sc /= W, nb /= W, mb /= W;
  Matrix3d Cpp = Matrix3d::Zero(), Csp = Matrix3d::Zero();
  Vector3d dp[64], ds[64];
  for (int i = 0; i < n; ++i) {
    dp[i] = d.P[std::size_t(idx[i])] - pc;
    ds[i] = d.S[std::size_t(idx[i])] - sc;
    Cpp += w[i] * dp[i] * dp[i].transpose();
    Csp += w[i] * ds[i] * dp[i].transpose();
  }
  // Prior on the normal direction: A nb = q (q = mb, the mean source normal; A_g nb for an affine pose).
  const Vector3d q = d.affine ? Vector3d(d.Ag * nb) : mb;
  const double lambda = d.eps * Cpp.trace();
  const double tau = 1e-9 * Cpp.trace() + 1e-15 * h2 * W;
  const Matrix3d G = Cpp + lambda * nb * nb.transpose() + tau * Matrix3d::Identity();
  const Matrix3d B = Csp + lambda * q * nb.transpose() + tau * d.P0;
  const Matrix3d Gi = G.inverse();
  const Matrix3d A = B * Gi;
  const Vector3d xc = x - pc;
  const Vector3d M = A * xc + sc;
  if (J) {
    if (uniform) {
      *J = A;
      return M;
    }
    // w_i = (1 - u_i)^3, u_i = |x - p_i|^2 / h^2, h^2 = |x - p_K|^2 (moves with x).
    Vector3d dw[64];
    Vector3d dW = Vector3d::Zero();
    for (int i = 0; i < n; ++i) {
      const double t = 1.0 - u[i];
      const double dphi = t > 0 ? -3.0 * t * t : 0.0;
      const Vector3d du = (2.0 * (x - d.P[std::size_t(idx[i])]) - 2.0 * u[i] * (x - pK)) / h2;
      dw[i] = dphi * du;
      dW += dw[i];
    }
    const Vector3d dh2 = 2.0 * (x - pK);
    for (int j = 0; j < 3; ++j) {
      Vector3d dpc = Vector3d::Zero(), dsc = Vector3d::Zero(), dnb = Vector3d::Zero(), dmb = Vector3d::Zero();
      Matrix3d dCpp = Matrix3d::Zero(), dCsp = Matrix3d::Zero();
      for (int i = 0; i < n; ++i) {
        const double g = dw[i][j];
        if (g == 0) continue;
        const std::size_t v = std::size_t(idx[i]);
        dpc += g * dp[i];
        dsc += g * ds[i];
        dnb += g * (d.NP[v] - nb);
        dmb += g * (d.NS[v] - mb);
        dCpp += g * dp[i] * dp[i].transpose();  // the centroid terms vanish: sum_i w_i dp_i = 0
        dCsp += g * ds[i] * dp[i].transpose();
      }
      dpc /= W, dsc /= W, dnb /= W, dmb /= W;
      const Vector3d dq = d.affine ? Vector3d(d.Ag * dnb) : dmb;
      const double dl = d.eps * dCpp.trace();
      const double dt = 1e-9 * dCpp.trace() + 1e-15 * (dh2[j] * W + h2 * dW[j]);
      const Matrix3d dG = dCpp + dl * nb * nb.transpose() + lambda * (dnb * nb.transpose() + nb * dnb.transpose()) +
                          dt * Matrix3d::Identity();
      const Matrix3d dB = dCsp + dl * q * nb.transpose() + lambda * (dq * nb.transpose() + q * dnb.transpose()) + dt * d.P0;
      const Matrix3d dA = (dB - A * dG) * Gi;
      J->col(j) = dA * xc + A * (Vector3d::Unit(j) - dpc) + dsc;
    }
  }
  return M;
}

MotionWarp::Point MotionWarp::eval(const Vector3d& x, bool with_jacobian) const {
  const Impl& d = *impl_;
  Point pt;
  const double r = shell_, r_in = 0.5 * shell_;
  // Outside the posed mesh's box grown by r, the distance to the posed surface exceeds r: identity. Then
  // only a point near the source's box can be a ghost.
  if (d.posed_box.exteriorDistance(x) > r) {
    pt.w = x;
    pt.posed_sd = d.posed_box.exteriorDistance(x);  // a lower bound; exact below where it is used
    // sd_p(x) > r here, so the ghost test below reduces to sd_s(x) < sd_p(x) / 2, with sd_p >= r.
    if (d.source_box.exteriorDistance(x) < 0.5 * r) {
      const double sdp = d.posed.signed_distance(x, &pt.posed_grad);
      if (d.source.signed_distance(x) < 0.5 * sdp) {
        pt.empty = true;
        pt.posed_sd = sdp;
      }
    }
    return pt;
  }
  Vector3d g;
  const double sd = d.posed.signed_distance(x, &g);
  pt.posed_sd = sd;
  pt.posed_grad = g;
  double beta = 1;
  Vector3d dbeta = Vector3d::Zero();
  if (sd >= r) {
    beta = 0;
  } else if (sd > r_in) {
    const double t = (sd - r_in) / (r - r_in);
    beta = 1.0 - t * t * (3.0 - 2.0 * t);
    dbeta = -(6.0 * t * (1.0 - t) / (r - r_in)) * g;
  }
  if (beta > 0) {
    Matrix3d JM;
    const Vector3d M = mls(x, with_jacobian ? &JM : nullptr);
    pt.w = x + beta * (M - x);
    if (with_jacobian) pt.J = Matrix3d::Identity() + beta * (JM - Matrix3d::Identity()) + (M - x) * dbeta.transpose();
  } else {
    pt.w = x;
  }
  // Ghost test: away from the posed surface (beyond the fully mapped inner shell, where the map is the
  // MLS fit itself), a point must map comparably far from the source surface.
  if (sd >= std::max(d.rho, r_in) && d.source_box.exteriorDistance(pt.w) < 0.5 * sd && d.source.signed_distance(pt.w) < 0.5 * sd)
    pt.empty = true;
  return pt;
}

void MotionWarp::apply(const Tensorf& points, bool with_jacobian, WarpedPoints& out) const {
  const Index N = points.rows();
  out.points.resize(N, 3);
  out.jacobian.resize(with_jacobian ? N : 0, 9);
  out.empty.assign(std::size_t(N), 0);
  out.empty_sdf.resize(N, 1);
  out.empty_gradient.resize(with_jacobian ? N : 0, 3);
  parallel_chunks(std::size_t(N), 256, [&](std::size_t b, std::size_t e, std::size_t) {
    for (std::size_t i = b; i < e; ++i) {
      const Index r = Index(i);
      const Point p = eval(row3(points, r), with_jacobian);
      for (int c = 0; c < 3; ++c) out.points(r, c) = float(p.w[c]);
      out.empty[i] = p.empty ? 1 : 0;
      out.empty_sdf(r, 0) = float(p.posed_sd);
      if (with_jacobian) {
        for (int a = 0; a < 3; ++a)
          for (int c = 0; c < 3; ++c) out.jacobian(r, 3 * a + c) = float(p.J(a, c));
        for (int c = 0; c < 3; ++c) out.empty_gradient(r, c) = float(p.posed_grad[c]);
      }
    }
  });
}

}  // namespace mneu
