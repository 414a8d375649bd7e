#pragma once
// optim/colour_editor.hpp: the colour edit one step at a time (paper Sec. 3.4, colour editing), with the
// state a step carries to the next: the supervising (vertex, camera) pairs and their frozen-density cache
// (field/frozen_density.hpp), their target colours, Adam's moments and the iteration count that keys the
// batch draws. colour_edit (colour_edit.hpp) is a loop over it; `mneu grad --mode color` shows one step.
//
// One step: draw `batch` supervising pairs (the first edited_fraction of them from the painted pairs),
// render their colours from the cache with the tape (the colour network alone), and minimise
//   loss_weight * mean over the batch and channels of (rendered - target)^2,
// then one Adam update of the colour network.
#include <cstdint>
#include <memory>
#include <vector>

#include <mneu/autodiff/var.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/optim/colour_edit.hpp>

namespace mneu::optim {

// What one step computed.
struct ColourStep {
  int iter = 0;                      // 0-based
  float loss = 0;
  std::vector<Eigen::Index> batch;   // the step's pairs: indices into the supervising pairs (repeats allowed)
  Tensorf d_rgb;                     // dL/d(rendered colour), one row per batch entry
  std::vector<Tensorf> grads;        // dL/dtheta, one per ColourEditor::params()
};

class ColourEditor {
 public:
  // Checks the inputs, finds the visible pairs over `cameras` and the augmentation cameras, chooses the
  // supervising pairs and caches their rays (the slow part). Only the colour network trains while the
  // editor lives. Errors: as colour_edit.
  ColourEditor(NeusModel& model, const Mesh& target, const std::vector<std::uint8_t>& painted,
               const std::vector<Camera>& cameras, const ColourEditOptions& opt);
  ~ColourEditor();
  ColourEditor(const ColourEditor&) = delete;
  ColourEditor& operator=(const ColourEditor&) = delete;

  // One step. update = false computes the same loss and gradients but leaves the network, Adam and the
  // iteration count as they were (what `mneu grad --mode color` shows).
  ColourStep step(bool update = true);
  // The target vertex of supervising pair k.
  Eigen::Index pair_vertex(Eigen::Index k) const;
  const std::vector<ad::Var<float>>& params() const;  // the colour network's, in gradient order
  // The report so far (errors after are filled by finish()).
  const ColourEditReport& report() const;
  // Renders every visible pair with the full renderer and fills the errors after; throws Error when a
  // parameter of the colour network is not finite.
  ColourEditReport finish();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mneu::optim
