#include <doctest/doctest.h>

#include <cmath>
#include <string>
#include <vector>

#include <mneu/extract/extract.hpp>
#include <mneu/optim/node_cache.hpp>

namespace test_node_cache {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using Eigen::Index;

namespace {
// The SDF network's last bias: adding delta to its first entry moves the field by delta / scale
// everywhere (measured below, not assumed).
ad::Var<float> last_bias(const NeusModel& model) {
  int last = -1;
  while (model.params().contains("sdf.lin" + std::to_string(last + 1) + ".bias")) ++last;
  REQUIRE(last >= 0);
  return model.params().at("sdf.lin" + std::to_string(last) + ".bias");
}
}  // namespace

TEST_CASE("per-node schedule: a node is re-evaluated once its own rate times the steps since reaches a fraction of its value") {
  NeusModel model(ModelConfig::small(), 3);
  Tensorf nodes(2000, 3);
  for (Index i = 0; i < nodes.rows(); ++i)
    for (int c = 0; c < 3; ++c) nodes(i, c) = -0.9f + 1.8f * float((i * 7919 + c * 104729) % 1000) / 999.f;
  optim::NodeCacheOptions o;
  o.per_node = true;
  o.refresh_every = 100;
  o.drift_fraction = 0;  // no band guard: the per-node rule alone
  o.probes = 0;
  o.rate_fraction = 0.1f;
  optim::NodeCache cache(nodes, o, nullptr);
  ad::Var<float> b = last_bias(model);
  const float shift = 2e-3f;
  CHECK(cache.update(model).kind == optim::PassKind::Fresh);
  const std::vector<float> v0 = cache.values();
  b.mutable_value()(0, 0) += shift;
  cache.audit(model);  // every node again: each now has a rate (its change since the fresh pass)
  const std::vector<float> v1 = cache.values();
  const float delta = v1[0] - v0[0];
  REQUIRE(delta > 0);
  for (std::size_t i = 0; i < v0.size(); ++i) REQUIRE(std::abs((v1[i] - v0[i]) - delta) < 1e-5f);
  b.mutable_value()(0, 0) += shift;
  const optim::NodePass p = cache.update(model);
  CHECK(p.kind == optim::PassKind::Partial);
  // Due: the nodes within rate x 1 step / rate_fraction = 10 delta of 0, and only those.
  std::int64_t due = 0;
  const std::vector<float> truth = evaluate_nodes(model, nodes);
  int wrong = 0;
  for (std::size_t i = 0; i < v1.size(); ++i) {
    const bool is_due = std::abs(v1[i]) <= 10 * delta;
    due += is_due;
    const float got = cache.values()[i];
    if (is_due ? std::abs(got - truth[i]) > 1e-6f : got != v1[i]) ++wrong;  // due: fresh; else kept as it was
  }
  MESSAGE("field moved " << delta << " a step; " << p.evaluated << " of " << nodes.rows() << " nodes re-evaluated, " << due
                         << " due");
  CHECK(due > 0);
  CHECK(due < nodes.rows());
  CHECK(p.evaluated == due);
  CHECK(wrong == 0);
  CHECK(cache.missed_sign_changes() == 0);
}

}  // namespace test_node_cache
