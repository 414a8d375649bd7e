#pragma once
// tests/neus_fixture.hpp: the models the sampler comparisons run on (tests/field, tests/extract): the
// fixture checkpoint (tests/data/neus: a NeuS with a background NeRF; its own variance gives inv_s 22),
// optionally with its variance set to another inv_s (2000: a sharp field), and the demo's trained small
// model (no background).
#include <cmath>
#include <string>

#include <mneu/core/npy.hpp>
#include <mneu/field/model.hpp>

namespace neus_fixture {

inline const std::string& data_dir() {
  static const std::string d = std::string(MNEU_TEST_DATA);
  return d;
}

// inv_s > 0: the variance set so that exp(10 variance) = inv_s.
inline mneu::NeusModel fixture(double inv_s = 0) {
  mneu::LoadOptions lo;
  lo.scale = mneu::read_npz(data_dir() + "/neus/expected.npz").at("scale").values_f32().at(0);
  mneu::NeusModel m = mneu::load_model(data_dir() + "/neus/ckpt_001000.pth", lo);
  if (inv_s > 0) {
    mneu::ad::Var<float> v = m.variance();
    v.mutable_value()(0, 0) = float(std::log(inv_s) / 10.0);
  }
  return m;
}

inline mneu::NeusModel scene_small() { return mneu::load_model(data_dir() + "/models/scene_small.safetensors"); }

}  // namespace neus_fixture
