// autodiff/fused_mlp.cpp: forward, input gradient and exact backward of the SDF MLP on row chunks.
//
// Notation per chunk of rows (matrices are rows x width): sigma = softplus_beta, s1_l = sigma'(z_l)
// (= sigmoid(beta z_l), 1 past the threshold), s2_l = sigma''(z_l) = beta s1 (1 - s1) (0 past it).
//
// Input-gradient pass (reverse mode for output 0 only):
//   u_last = c = e_0 / scale                     (seed: y_0 = z_last,0 / scale)
//   q_l = u_l W_l                                (gradient with respect to p_l)
//   r_{l-1} = q_l (or q_l[:, :n] / sqrt2 at a skip layer), v_e += q_0 and q_skip[:, n:] / sqrt2
//   u_{l-1} = r_{l-1} * s1_{l-1}
//   g = scale * J_e^T v_e                        (J_e: encoding Jacobian; x_in = scale x)
// Backward of the op, adjoints ybar (of y) and gbar (of g):
//  (a) through the input-gradient pass, in forward layer order:
//   vebar = scale * J_e gbar
//   qbar_0 = vebar; qbar_l = rbar_{l-1} (or [rbar_{l-1}, vebar] / sqrt2 at a skip layer)
//   Wbar_l += u_l^T qbar_l;  ubar_l = qbar_l W_l^T
//   rbar_l = ubar_l * s1_l;  zbb_l = ubar_l * r_l * s2_l     (the second-derivative term)
//  (b) ordinary backprop with the extra zbb_l:
//   zbar_last = ybar (column 0 / scale); Wbar_l += zbar_l^T p_l; bbar_l += colsum(zbar_l)
//   abar_{l-1} = (zbar_l W_l)[:, :n] (/ sqrt2 at a skip layer); zbar_{l-1} = abar_{l-1} * s1_{l-1} + zbb_{l-1}
//  (c) xbar = scale * J_e^T ebar + scale^2 * sum_k v_e,k e''_k gbar_j(k)
#include <mneu/autodiff/fused_mlp.hpp>

#include <cmath>
#include <memory>
#include <optional>
#include <type_traits>

#include <mneu/autodiff/ops.hpp>
#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/kernel.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu::ad {

using Eigen::Index;

bool MlpSpec::is_skip(int l) const {
  for (int s : skip)
    if (s == l) return true;
  return false;
}

int MlpSpec::in_dim(int l) const {
  if (l == 0) return enc_dim();
  return dims[l - 1] + (is_skip(l) ? enc_dim() : 0);
}

MlpSpec MlpSpec::neus_sdf(int hidden, int n_layers, int multires, float scale, std::vector<int> skip, int d_out) {
  MlpSpec s;
  s.multires = multires;
  s.scale = scale;
  s.skip = skip;
  const int enc = s.enc_dim();
  // NeuS: dims = [enc, hidden x n_layers, d_out]; a layer followed by a skip layer outputs hidden - enc.
  for (int l = 0; l <= n_layers; ++l) {
    const int out = l == n_layers ? d_out : hidden;
    bool next_skip = false;
    for (int k : skip) next_skip = next_skip || (k == l + 1);
    s.dims.push_back(next_skip ? out - enc : out);
  }
  return s;
}

void MlpSpec::check() const {
  if (dims.empty()) throw Error("mlp: no layers");
  for (int s : skip)
    if (s <= 0 || s >= layers()) throw Error("mlp: skip layer " + std::to_string(s) + " out of range");
  for (int d : dims)
    if (d <= 0) throw Error("mlp: layer width must be positive");
  if (d_in <= 0 || multires < 0) throw Error("mlp: bad input size or encoding");
}

namespace {

constexpr Index kChunk = 256;
constexpr std::size_t kMaxGroups = 16;
const double kInvSqrt2 = 1.0 / std::sqrt(2.0);

template <class S>
struct Chunk {
  Tensor<S> e, de, d2e;          // encoding, its derivative and second derivative (each e_k depends on one x_j)
  std::vector<Tensor<S>> a, s1;  // hidden activations and sigma'
  std::vector<Tensor<S>> r;      // gradient with respect to a_l in the input-gradient pass
  Tensor<S> ve;                  // gradient with respect to e
  Tensor<S> z, buf;              // scratch: the layer's product, a skip layer's input
};

// The weights packed for the micro-kernel (kernel.hpp), once per pass and shared by all chunks: wt[l] is
// B = W_l^T (the layer's product p W^T and ubar = qbar W^T), w[l] is B = W_l (q = u W and pbar = zbar W).
template <class S>
class PackedWeights {
 public:
  PackedWeights(const std::vector<const Tensor<S>*>& W, bool need_wt, bool need_w) : own_wt_(W.size()), own_w_(W.size()) {
    parallel_chunks(W.size(), 1, [&](std::size_t l, std::size_t, std::size_t) {
      if (need_wt) own_wt_[l] = PackedMatrix<S>(*W[l], true);
      if (need_w) own_w_[l] = PackedMatrix<S>(*W[l], false);
    });
  }
  // Views of packs made before (PreparedMlp).
  PackedWeights(const std::vector<PackedMatrix<S>>& wt, const std::vector<PackedMatrix<S>>& w) : wt_(&wt), w_(&w) {}
  PackedWeights(const PackedWeights&) = delete;
  PackedWeights& operator=(const PackedWeights&) = delete;
  const PackedMatrix<S>& wt(int l) const { return (*wt_)[std::size_t(l)]; }
  const PackedMatrix<S>& w(int l) const { return (*w_)[std::size_t(l)]; }

 private:
  std::vector<PackedMatrix<S>> own_wt_, own_w_;
  const std::vector<PackedMatrix<S>>* wt_ = &own_wt_;
  const std::vector<PackedMatrix<S>>* w_ = &own_w_;
};

// Encoding of x_in (rows x d_in): block 0 = x, then for each frequency f: sin(f x), cos(f x).
template <class S>
void encode(const MlpSpec& sp, const Tensor<S>& xin, Chunk<S>& c, bool derivs) {
  const Index R = xin.rows(), D = sp.d_in, E = sp.enc_dim();
  c.e.resize(R, E);
  if (derivs) {
    c.de.resize(R, E);
    c.d2e.resize(R, E);
  }
  c.e.leftCols(D) = xin;
  if (derivs) {
    c.de.leftCols(D).setOnes();
    c.d2e.leftCols(D).setZero();
  }
  for (int i = 0; i < sp.multires; ++i) {
    const S f = S(std::ldexp(1.0, i));
    const Index os = D + 2 * D * i, oc = os + D;
    auto fx = (xin.array() * f).eval();
    auto sn = fx.sin().eval();
    auto cs = fx.cos().eval();
    c.e.middleCols(os, D) = sn.matrix();
    c.e.middleCols(oc, D) = cs.matrix();
    if (derivs) {
      c.de.middleCols(os, D) = (cs * f).matrix();    // d sin(fx) = f cos(fx)
      c.de.middleCols(oc, D) = (-sn * f).matrix();   // d cos(fx) = -f sin(fx)
      c.d2e.middleCols(os, D) = (-sn * (f * f)).matrix();
      c.d2e.middleCols(oc, D) = (-cs * (f * f)).matrix();
    }
  }
}

// Sum over the encoding columns that belong to each input coordinate: (rows x E) -> (rows x d_in).
template <class S>
Tensor<S> fold_coords(const MlpSpec& sp, const Tensor<S>& m) {
  const Index D = sp.d_in;
  Tensor<S> out = m.leftCols(D);
  for (Index o = D; o < m.cols(); o += D) out += m.middleCols(o, D);
  return out;
}

// Spread (rows x d_in) over the encoding columns: column k gets v[:, j(k)].
template <class S>
Tensor<S> spread_coords(const MlpSpec& sp, const Tensor<S>& v) {
  const Index D = sp.d_in, E = sp.enc_dim();
  Tensor<S> out(v.rows(), E);
  for (Index o = 0; o < E; o += D) out.middleCols(o, D) = v;
  return out;
}

// Softplus in place and its derivative s1 = sigmoid(beta z), PyTorch's threshold semantics
// (beta z > threshold: z itself and derivative 1). Evaluated with Eigen's packet math in one pass: the
// stable form max(z, 0) + log1p(exp(-|beta z|)) / beta has no overflow and no branch. With e =
// exp(-|beta z|) in (0, 1], log1p(e) = 2 atanh(t), t = e / (2 + e) in (0, 1/3] (no cancellation): in
// float the odd series of atanh to t^13 (truncation below 2e-8 relative), with one division shared by t
// and the sigmoid; in double log(u) * e / (u - 1), u = 1 + e (exact to rounding, e for u == 1). Both
// agree with PyTorch's log1p(exp(beta z)) / beta to rounding.
template <class S>
void softplus_inplace(const MlpSpec& sp, Tensor<S>& z, Tensor<S>* s1) {
  using namespace Eigen::internal;
  using P = typename packet_traits<S>::type;
  constexpr Index W = unpacket_traits<P>::size;
  const S beta = S(sp.beta), thr = S(sp.threshold), ib = S(1) / beta;
  if (s1) s1->resize(z.rows(), z.cols());
  S* zp = z.data();
  S* sp1 = s1 ? s1->data() : nullptr;
  const Index n = z.size();
  const P vb = pset1<P>(beta), vt = pset1<P>(thr), vib = pset1<P>(ib), one = pset1<P>(S(1)), zero = pset1<P>(S(0));
  Index i = 0;
  for (; i + W <= n; i += W) {
    const P x = ploadu<P>(zp + i);
    const P bz = pmul(x, vb);
    const P past = pcmp_lt(vt, bz);
    const P e = pexp(pnegate(pabs(bz)));  // in (0, 1]
    const P u = padd(one, e);
    P l1p, inv;  // log1p(e) and 1 / u
    if constexpr (std::is_same_v<S, float>) {
      const P v = padd(u, one);                        // 2 + e
      const P r = pdiv(one, pmul(u, v));               // 1 / ((1 + e)(2 + e))
      const P t = pmul(pmul(e, u), r), t2 = pmul(t, t);  // e / (2 + e)
      P poly = pset1<P>(1.f / 13);
      for (const float c : {1.f / 11, 1.f / 9, 1.f / 7, 1.f / 5, 1.f / 3, 1.f}) poly = pmadd(poly, t2, pset1<P>(c));
      l1p = pmul(padd(t, t), poly);
      inv = pmul(v, r);
    } else {
      const P d = psub(u, one);
      l1p = pselect(pcmp_eq(d, zero), e, pdiv(pmul(plog(u), e), d));
      inv = pdiv(one, u);
    }
    const P spv = padd(pmax(x, zero), pmul(l1p, vib));
    pstoreu(zp + i, pselect(past, x, spv));
    if (sp1) {
      const P sig = pselect(pcmp_lt(bz, zero), pmul(e, inv), inv);  // sigmoid(-|bz|) = e/(1+e); sigmoid(|bz|) = 1/(1+e)
      pstoreu(sp1 + i, pselect(past, one, sig));
    }
  }
  for (; i < n; ++i) {
    const S x = zp[i], bz = x * beta;
    if (sp1) sp1[i] = bz > thr ? S(1) : S(1) / (S(1) + std::exp(-bz));
    zp[i] = bz > thr ? x : std::max(x, S(0)) + std::log1p(std::exp(-std::abs(bz))) * ib;
  }
}

// The input of layer l: the encoding, the previous activation, or (skip layers) both scaled by 1/sqrt 2,
// built in buf (a reference, not a per-layer copy).
template <class S>
const Tensor<S>& layer_input(const MlpSpec& sp, int l, const Chunk<S>& c, Tensor<S>& buf) {
  if (l == 0) return c.e;
  if (!sp.is_skip(l)) return c.a[l - 1];
  buf.resize(c.e.rows(), sp.in_dim(l));
  const Index n = c.a[l - 1].cols();
  buf.leftCols(n) = c.a[l - 1] * S(kInvSqrt2);
  buf.rightCols(c.e.cols()) = c.e * S(kInvSqrt2);
  return buf;
}

// Forward on one chunk. Writes y (and g) into out rows; keeps what backward needs in c when `keep`.
template <class S>
void forward_chunk(const MlpSpec& sp, const PackedWeights<S>& P, const std::vector<const Tensor<S>*>& W,
                   const std::vector<const Tensor<S>*>& B, const Tensor<S>& x, bool with_grad, bool keep, Chunk<S>& c, Eigen::Ref<Tensor<S>> out) {
  const int L = sp.layers();
  const Tensor<S> xin = x * S(sp.scale);
  encode(sp, xin, c, with_grad || keep);
  c.a.resize(L - 1);  // resized, not reassigned: a reused workspace keeps its buffers
  c.s1.resize(L - 1);
  // Inference (no input gradient, nothing kept for backward) needs neither sigma' nor a copy of z.
  const bool need_s1 = with_grad || keep;
  Tensor<S>& z = c.z;
  for (int l = 0; l < L; ++l) {
    matmul_packed<S>(z, layer_input(sp, l, c, c.buf), P.wt(l), B[l]->data());  // z = p W^T + b
    if (l < L - 1) {
      softplus_inplace(sp, z, need_s1 ? &c.s1[l] : nullptr);
      if (need_s1) {
        c.a[l] = z;
      } else {
        c.a[l].swap(z);
        if (l > 0) z.swap(c.a[l - 1]);  // a_{l-1} is no longer needed: its buffer takes the next product
      }
    }
  }
  const Index d_out = sp.d_out();
  out.leftCols(d_out) = z;
  out.col(0) /= S(sp.scale);
  if (keep) {  // a chunk kept for backward holds only what backward reads
    c.z = Tensor<S>();
    c.buf = Tensor<S>();
  }
  if (!with_grad) return;
  // Input gradient of y_0.
  const Index R = x.rows();
  c.r.assign(L - 1, Tensor<S>());
  c.ve = Tensor<S>::Zero(R, sp.enc_dim());
  Tensor<S> q = W[L - 1]->row(0).replicate(R, 1) * S(1.0 / sp.scale);  // u_last W_last with u_last = e_0/scale
  for (int l = L - 1; l >= 0; --l) {
    if (l < L - 1) matmul_packed<S>(q, (c.r[l].array() * c.s1[l].array()).matrix(), P.w(l));  // q_l = u_l W_l
    if (l == 0) {
      c.ve += q;
    } else if (sp.is_skip(l)) {
      const Index n = c.a[l - 1].cols();
      c.r[l - 1] = q.leftCols(n) * S(kInvSqrt2);
      c.ve += q.rightCols(sp.enc_dim()) * S(kInvSqrt2);
    } else {
      c.r[l - 1] = q;
    }
  }
  const Tensor<S> gx = fold_coords(sp, Tensor<S>((c.ve.array() * c.de.array()).matrix())) * S(sp.scale);
  out.rightCols(sp.d_in) = gx;
  if (!keep) {
    c.r.clear();
  }
}

template <class S>
struct Grads {
  std::vector<Tensor<S>> W, b;
  void init(const MlpSpec& sp) {
    W.resize(sp.layers());
    b.resize(sp.layers());
    for (int l = 0; l < sp.layers(); ++l) {
      W[l] = Tensor<S>::Zero(sp.dims[l], sp.in_dim(l));
      b[l] = Tensor<S>::Zero(1, sp.dims[l]);
    }
  }
};

// Backward on one chunk, accumulating parameter adjoints into G and writing xbar rows.
template <class S>
void backward_chunk(const MlpSpec& sp, const PackedWeights<S>& P, const Chunk<S>& c, bool with_grad,
                    const Tensor<S>& Ybar, bool want_x, Grads<S>& G, Eigen::Ref<Tensor<S>> xbar) {
  const int L = sp.layers();
  const Index R = Ybar.rows(), d_out = sp.d_out(), E = sp.enc_dim();
  const S scale = S(sp.scale), beta = S(sp.beta);
  std::vector<Tensor<S>> zbb(L - 1);
  Tensor<S> ebar = Tensor<S>::Zero(R, E);
  Tensor<S> xb = Tensor<S>::Zero(R, sp.d_in);
  if (with_grad) {
    const Tensor<S> gbar = Ybar.rightCols(sp.d_in);
    if (!gbar.isZero(0)) {
      // (a) through the input-gradient pass.
      const Tensor<S> vebar = (spread_coords(sp, gbar).array() * c.de.array() * scale).matrix();
      if (want_x)
        xb += fold_coords(sp, Tensor<S>((c.ve.array() * c.d2e.array() * spread_coords(sp, gbar).array()).matrix())) *
              (scale * scale);
      Tensor<S> rbar_prev, qbar, ubar;
      for (int l = 0; l < L; ++l) {
        if (l == 0) {
          qbar = vebar;
        } else {
          const Tensor<S>& s1 = c.s1[l - 1];
          rbar_prev = (ubar.array() * s1.array()).matrix();
          zbb[l - 1] = (ubar.array() * c.r[l - 1].array() * (beta * s1.array() * (S(1) - s1.array()))).matrix();
          if (sp.is_skip(l)) {
            qbar.resize(R, sp.in_dim(l));
            qbar.leftCols(rbar_prev.cols()) = rbar_prev * S(kInvSqrt2);
            qbar.rightCols(E) = vebar * S(kInvSqrt2);
          } else {
            qbar = rbar_prev;
          }
        }
        if (l == L - 1) {
          G.W[l].row(0) += qbar.colwise().sum() * (S(1) / scale);  // u_last = e_0 / scale
        } else {
          const Tensor<S> u = (c.r[l].array() * c.s1[l].array()).matrix();
          matmul_tn<S>(G.W[l], u, qbar, true);  // Wbar_l += u_l^T qbar_l
          matmul_packed<S>(ubar, qbar, P.wt(l));    // ubar_l = qbar_l W_l^T
        }
      }
    }
  }
  // (b) ordinary backprop with the second-derivative terms.
  Tensor<S> zbar = Ybar.leftCols(d_out);
  zbar.col(0) /= scale;
  const bool ybar_zero = zbar.isZero(0);
  Tensor<S> pbar, buf;
  for (int l = L - 1; l >= 0; --l) {
    if (!(l == L - 1 && ybar_zero)) {
      matmul_tn<S>(G.W[l], zbar, layer_input(sp, l, c, buf), true);  // Wbar_l += zbar_l^T p_l
      G.b[l] += zbar.colwise().sum();
      if (l > 0 || want_x) matmul_packed<S>(pbar, zbar, P.w(l));  // pbar_l = zbar_l W_l
    } else if (l > 0 || want_x) {
      pbar = Tensor<S>::Zero(R, sp.in_dim(l));
    }
    if (l == 0) {
      if (want_x) ebar += pbar;
      break;
    }
    const Index n = sp.dims[l - 1];
    Tensor<S> abar;
    if (sp.is_skip(l)) {
      abar = pbar.leftCols(n) * S(kInvSqrt2);
      ebar += pbar.rightCols(E) * S(kInvSqrt2);
    } else {
      abar = pbar;
    }
    zbar = (abar.array() * c.s1[l - 1].array()).matrix();
    if (zbb[l - 1].size()) zbar += zbb[l - 1];
  }
  if (want_x) {
    xb += fold_coords(sp, Tensor<S>((ebar.array() * c.de.array()).matrix())) * scale;
    xbar = xb;
  }
}

template <class S>
std::vector<const Tensor<S>*> values_of(const std::vector<Var<S>>& v) {
  std::vector<const Tensor<S>*> r;
  for (const auto& x : v) r.push_back(&x.value());
  return r;
}

template <class S>
void check_shapes(const MlpSpec& sp, Index xcols, const std::vector<const Tensor<S>*>& W,
                  const std::vector<const Tensor<S>*>& B) {
  sp.check();
  if (xcols != sp.d_in) throw Error("mlp: input has " + std::to_string(xcols) + " columns, expected " + std::to_string(sp.d_in));
  if (int(W.size()) != sp.layers() || int(B.size()) != sp.layers()) throw Error("mlp: need one weight and bias per layer");
  for (int l = 0; l < sp.layers(); ++l) {
    if (W[l]->rows() != sp.dims[l] || W[l]->cols() != sp.in_dim(l))
      throw Error("mlp: layer " + std::to_string(l) + " weight is (" + std::to_string(W[l]->rows()) + " x " +
                  std::to_string(W[l]->cols()) + "), expected (" + std::to_string(sp.dims[l]) + " x " +
                  std::to_string(sp.in_dim(l)) + ")");
    if (B[l]->rows() != 1 || B[l]->cols() != sp.dims[l])
      throw Error("mlp: layer " + std::to_string(l) + " bias must be (1 x " + std::to_string(sp.dims[l]) + ")");
  }
}

}  // namespace

template <class S>
Var<S> fused_mlp(const MlpSpec& sp, const Var<S>& x, const std::vector<Var<S>>& W, const std::vector<Var<S>>& b,
                 bool with_grad) {
  const auto Wv = values_of(W), Bv = values_of(b);
  check_shapes(sp, x.cols(), Wv, Bv);
  const Index N = x.rows();
  const Index ocols = sp.d_out() + (with_grad ? sp.d_in : 0);
  Tensor<S> out(N, ocols);
  bool record = grad_enabled() && x.requires_grad();
  for (const auto& w : W) record = record || (grad_enabled() && w.requires_grad());
  for (const auto& v : b) record = record || (grad_enabled() && v.requires_grad());
  const std::size_t nc = num_chunks(std::size_t(N), std::size_t(kChunk));
  auto cache = std::make_shared<std::vector<Chunk<S>>>(record ? nc : 0);
  const PackedWeights<S> P(Wv, true, with_grad);
  parallel_chunks(std::size_t(N), std::size_t(kChunk), [&](std::size_t b0, std::size_t e0, std::size_t ci) {
    Chunk<S> local;
    Chunk<S>& c = record ? (*cache)[ci] : local;
    const Tensor<S> xc = x.value().middleRows(Index(b0), Index(e0 - b0));
    forward_chunk<S>(sp, P, Wv, Bv, xc, with_grad, record, c, out.middleRows(Index(b0), Index(e0 - b0)));
  });
  std::vector<Var<S>> inputs{x};
  inputs.insert(inputs.end(), W.begin(), W.end());
  inputs.insert(inputs.end(), b.begin(), b.end());
  return make_op<S>("fused_mlp", std::move(out), std::move(inputs),
                    [sp, with_grad, cache, N](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
                      if (grad_enabled())
                        throw Error("fused_mlp: its backward is not recorded (no third order); "
                                    "use composite_mlp for create_graph through the network");
                      const int L = sp.layers();
                      std::vector<Var<S>> Wi(in.begin() + 1, in.begin() + 1 + L);
                      const PackedWeights<S> P(values_of(Wi), with_grad, true);
                      const bool want_x = in[0].requires_grad();
                      const std::size_t nc = cache->size();
                      const std::size_t ng = std::min(nc, kMaxGroups);
                      std::vector<Grads<S>> part(ng);
                      Tensor<S> xbar(want_x ? N : 0, sp.d_in);
                      // Fixed groups of consecutive chunks, summed in group order: thread-count independent.
                      parallel_chunks(ng, 1, [&](std::size_t gi, std::size_t, std::size_t) {
                        part[gi].init(sp);
                        const std::size_t c0 = gi * nc / ng, c1 = (gi + 1) * nc / ng;
                        for (std::size_t ci = c0; ci < c1; ++ci) {
                          const Index r0 = Index(ci) * kChunk, nr = std::min<Index>(kChunk, N - r0);
                          const Tensor<S> Yb = g.value().middleRows(r0, nr);
                          Tensor<S> xb_dummy(0, sp.d_in);
                          backward_chunk<S>(sp, P, (*cache)[ci], with_grad, Yb, want_x, part[gi],
                                         want_x ? Eigen::Ref<Tensor<S>>(xbar.middleRows(r0, nr))
                                                : Eigen::Ref<Tensor<S>>(xb_dummy));
                        }
                      });
                      for (std::size_t gi = 1; gi < ng; ++gi)
                        for (int l = 0; l < L; ++l) {
                          part[0].W[l] += part[gi].W[l];
                          part[0].b[l] += part[gi].b[l];
                        }
                      std::vector<Var<S>> r(in.size());
                      if (want_x) r[0] = constant(std::move(xbar));
                      for (int l = 0; l < L; ++l) {
                        if (in[1 + l].requires_grad()) r[1 + l] = constant(std::move(part[0].W[l]));
                        if (in[1 + L + l].requires_grad()) r[1 + L + l] = constant(std::move(part[0].b[l]));
                      }
                      return r;
                    });
}

template <class S>
Var<S> positional_encoding(const Var<S>& x, int multires) {
  std::vector<Var<S>> parts{x};
  for (int i = 0; i < multires; ++i) {
    const Var<S> fx = scale(x, S(std::ldexp(1.0, i)));
    parts.push_back(sin(fx));
    parts.push_back(cos(fx));
  }
  return parts.size() == 1 ? x : concat_cols(parts);
}

template <class S>
Var<S> composite_mlp(const MlpSpec& sp, const Var<S>& x, const std::vector<Var<S>>& W, const std::vector<Var<S>>& b,
                     bool with_grad) {
  check_shapes(sp, x.cols(), values_of(W), values_of(b));
  // grad_x needs the forward recorded even when the caller is in NoGrad (e.g. finite differences).
  std::optional<EnableGrad> on;
  if (with_grad) on.emplace();
  // With the input gradient we differentiate with respect to a copy of x that requires grad.
  Var<S> xv = x;
  if (with_grad && !x.requires_grad()) xv = param(Tensor<S>(x.value()));
  const Var<S> e = positional_encoding(scale(xv, S(sp.scale)), sp.multires);
  Var<S> h = e;
  const int L = sp.layers();
  for (int l = 0; l < L; ++l) {
    if (sp.is_skip(l)) h = scale(concat_cols(std::vector<Var<S>>{h, e}), S(kInvSqrt2));
    h = linear(h, W[l], b[l]);
    if (l < L - 1) h = softplus(h, S(sp.beta), S(sp.threshold));
  }
  const Index d_out = sp.d_out();
  Var<S> y0 = scale(slice_cols(h, 0, 1), S(1.0 / sp.scale));
  Var<S> y = d_out > 1 ? concat_cols(std::vector<Var<S>>{y0, slice_cols(h, 1, d_out - 1)}) : y0;
  if (!with_grad) return y;
  Var<S> gx = grad(std::vector<Var<S>>{y0}, std::vector<Var<S>>{xv}, {}, /*create_graph=*/true)[0];
  return concat_cols(std::vector<Var<S>>{y, gx});
}

template <class S>
PreparedMlp<S>::PreparedMlp(MlpSpec sp, std::vector<Tensor<S>> Wl, std::vector<Tensor<S>> bl, bool input_grad)
    : spec(std::move(sp)), W(std::move(Wl)), b(std::move(bl)), wt(W.size()), w(input_grad ? W.size() : 0) {
  std::vector<const Tensor<S>*> Wv, Bv;
  for (const auto& m : W) Wv.push_back(&m);
  for (const auto& v : b) Bv.push_back(&v);
  check_shapes(spec, spec.d_in, Wv, Bv);
  parallel_chunks(W.size(), 1, [&](std::size_t l, std::size_t, std::size_t) {
    wt[l] = PackedMatrix<S>(W[l], true);
    if (!w.empty()) w[l] = PackedMatrix<S>(W[l], false);
  });
}

namespace {

// Both inference forms: x's rows in chunks, in parallel, on packed weights P (of W).
template <class S>
void infer_chunks(const MlpSpec& sp, const PackedWeights<S>& P, const std::vector<const Tensor<S>*>& Wv,
                  const std::vector<const Tensor<S>*>& Bv, const Tensor<S>& x, bool with_grad, Tensor<S>& out) {
  const Index N = x.rows();
  out.resize(N, sp.d_out() + (with_grad ? sp.d_in : 0));
  parallel_chunks(std::size_t(N), std::size_t(kChunk), [&](std::size_t b0, std::size_t e0, std::size_t) {
    // One workspace per thread, reused by its chunks and calls: no page faults for the chunk's buffers.
    thread_local Chunk<S> c;
    const Tensor<S> xc = x.middleRows(Index(b0), Index(e0 - b0));
    forward_chunk<S>(sp, P, Wv, Bv, xc, with_grad, false, c, out.middleRows(Index(b0), Index(e0 - b0)));
  });
}

}  // namespace

template <class S>
void mlp_infer(const PreparedMlp<S>& pm, const Tensor<S>& x, bool with_grad, Tensor<S>& out) {
  if (x.cols() != pm.spec.d_in)
    throw Error("mlp_infer: x has " + std::to_string(x.cols()) + " columns, the network takes " + std::to_string(pm.spec.d_in));
  if (with_grad && pm.w.size() != pm.W.size()) throw Error("mlp_infer: the input gradient of a network prepared without it");
  std::vector<const Tensor<S>*> Wv, Bv;
  for (const auto& w : pm.W) Wv.push_back(&w);
  for (const auto& v : pm.b) Bv.push_back(&v);
  infer_chunks(pm.spec, PackedWeights<S>(pm.wt, pm.w), Wv, Bv, x, with_grad, out);
}

template <class S>
void mlp_infer(const MlpSpec& sp, const std::vector<Tensor<S>>& W, const std::vector<Tensor<S>>& b, const Tensor<S>& x,
               bool with_grad, Tensor<S>& out) {
  std::vector<const Tensor<S>*> Wv, Bv;
  for (const auto& w : W) Wv.push_back(&w);
  for (const auto& v : b) Bv.push_back(&v);
  check_shapes(sp, x.cols(), Wv, Bv);
  infer_chunks(sp, PackedWeights<S>(Wv, true, with_grad), Wv, Bv, x, with_grad, out);
}

#define MNEU_FUSED_INSTANTIATE(S)                                                                              \
  template Var<S> fused_mlp(const MlpSpec&, const Var<S>&, const std::vector<Var<S>>&, const std::vector<Var<S>>&, \
                            bool);                                                                             \
  template Var<S> composite_mlp(const MlpSpec&, const Var<S>&, const std::vector<Var<S>>&,                      \
                                const std::vector<Var<S>>&, bool);                                             \
  template Var<S> positional_encoding(const Var<S>&, int);                                                     \
  template void mlp_infer(const MlpSpec&, const std::vector<Tensor<S>>&, const std::vector<Tensor<S>>&,         \
                          const Tensor<S>&, bool, Tensor<S>&);                                                  \
  template struct PreparedMlp<S>;                                                                              \
  template void mlp_infer(const PreparedMlp<S>&, const Tensor<S>&, bool, Tensor<S>&);

MNEU_FUSED_INSTANTIATE(float)
MNEU_FUSED_INSTANTIATE(double)

}  // namespace mneu::ad
