#include <mneu/optim/adam.hpp>

#include <cmath>
#include <cstring>

#include <mneu/core/error.hpp>

namespace mneu::optim {

Adam::Adam(std::vector<ad::Var<float>> params, AdamOptions opt, std::vector<ParamGroup> groups) : opt_(opt) {
  for (auto& p : params) {
    Slot s{p, Tensor<float>::Zero(p.rows(), p.cols()), Tensor<float>::Zero(p.rows(), p.cols()), opt.lr, false};
    for (const auto& g : groups)
      if (p.name().compare(0, g.prefix.size(), g.prefix) == 0) {
        s.lr = g.lr;
        s.frozen = g.frozen;
        break;
      }
    if (s.frozen) p.node->requires_grad = false;
    slots_.push_back(std::move(s));
  }
}

double Adam::current_lr(std::size_t i) const {
  const double f = schedule_ ? schedule_(t_ + 1) : 1.0;
  return slots_.at(i).lr * f;
}

void Adam::step() {
  ++t_;
  const double factor = schedule_ ? schedule_(t_) : 1.0;
  for (auto& s : slots_) {
    if (s.frozen || !s.p.grad().defined()) continue;
    ++s.t;
    const double lr = s.lr * factor;
    const double bc1 = 1 - std::pow(opt_.beta1, double(s.t));
    const double bc2_sqrt = std::sqrt(1 - std::pow(opt_.beta2, double(s.t)));
    const float b1 = float(opt_.beta1), b2 = float(opt_.beta2), eps = float(opt_.eps);
    const float step_size = float(lr / bc1), inv_bc2 = float(1.0 / bc2_sqrt), wd = float(opt_.weight_decay);
    Tensor<float>& p = s.p.mutable_value();
    const Tensor<float>& g0 = s.p.grad().value();
    auto pa = p.array();
    auto g = (g0.array() + wd * pa).eval();
    s.m.array() = b1 * s.m.array() + (1 - b1) * g;
    s.v.array() = b2 * s.v.array() + (1 - b2) * g * g;
    pa -= step_size * s.m.array() / (s.v.array().sqrt() * inv_bc2 + eps);
  }
}

void Adam::zero_grad() {
  for (auto& s : slots_) s.p.zero_grad();
}

SafeTensors Adam::state() const {
  SafeTensors st;
  st.metadata["adam_step"] = std::to_string(t_);
  for (const auto& s : slots_) {
    const std::vector<std::int64_t> shape{s.m.rows(), s.m.cols()};
    st.tensors[s.p.name() + ".exp_avg"] = st_from_f32(s.m.data(), shape);
    st.tensors[s.p.name() + ".exp_avg_sq"] = st_from_f32(s.v.data(), shape);
    const std::int64_t t = s.t;
    StTensor tt;
    tt.dtype = "I64";
    tt.bytes.assign(reinterpret_cast<const char*>(&t), sizeof t);
    st.tensors[s.p.name() + ".step"] = tt;
  }
  return st;
}

void Adam::load_state(const SafeTensors& st, const std::string& file) {
  auto it = st.metadata.find("adam_step");
  if (it == st.metadata.end()) throw Error(file, "metadata", "missing adam_step");
  t_ = std::stol(it->second);
  for (auto& s : slots_) {
    for (auto [suffix, dst] : {std::pair<const char*, Tensor<float>*>{".exp_avg", &s.m}, {".exp_avg_sq", &s.v}}) {
      auto t = st.tensors.find(s.p.name() + suffix);
      if (t == st.tensors.end()) throw Error(file, "tensor '" + s.p.name() + suffix + "'", "missing");
      const auto vals = t->second.as_f32();
      if (std::int64_t(vals.size()) != dst->size())
        throw Error(file, "tensor '" + s.p.name() + suffix + "'",
                    "has " + std::to_string(vals.size()) + " values, expected " + std::to_string(dst->size()));
      std::copy(vals.begin(), vals.end(), dst->data());
    }
    auto ts = st.tensors.find(s.p.name() + ".step");
    if (ts == st.tensors.end() || ts->second.dtype != "I64" || ts->second.bytes.size() != 8)
      throw Error(file, "tensor '" + s.p.name() + ".step'", "missing or not a single I64");
    std::int64_t v;
    std::memcpy(&v, ts->second.bytes.data(), 8);
    s.t = v;
  }
}

std::function<double(long)> neus_schedule(long warm_up, long end, double alpha) {
  return [=](long t) {
    if (t < warm_up) return double(t) / double(warm_up);
    const double p = double(t - warm_up) / double(std::max<long>(1, end - warm_up));
    return (std::cos(M_PI * std::min(p, 1.0)) + 1.0) * 0.5 * (1 - alpha) + alpha;
  };
}

}  // namespace mneu::optim
