// mneu grad: the gradient of ONE editing step, as per-vertex data on a mesh and per-parameter norms.
// Both modes run the edit's own step (optim/geometry_editor.hpp, optim/colour_editor.hpp) with the
// network left as it was, so what is shown IS the first step of `mneu edit` with the same options and seed.
//
// --mode geometry (first step at --octree-depth): an octree built from the source and target vertices,
// marching tets on the SDF at its nodes, and
//   L = Chamfer_mean(extracted vertices V, target samples) + eikonal * Eikonal + preserve * preservation
// The preservation term (with --source) is zero with zero gradient at the first step.
// The output is the extracted mesh with per-vertex scalars gx gy gz = dL/dV (in the coordinates of the
// written file: NeuS space with --space neus; world: A^-T dL/dV_neus for scale_mat's 3x3 part A) and
// grad_mag = |dL/dV|. The parameter table is that of the SDF network (the only one the edit trains).
//
// --mode color: the colour edit's supervising pairs (visible (vertex, camera) pairs over --views sphere
// cameras and --aug-cameras augmentation cameras, at most --pairs of them), painted vertices as the
// edit finds them against --source (every vertex without one), and the first step's batch of
// --color-batch pairs with the edit's loss. The output is the target mesh with gr gg gb = dL/d(rendered
// colour) summed over the batch's pairs of each vertex (zero for vertices not in the batch), grad_mag
// and views (the vertex's pairs in the batch); the table is that of the colour network.
//
// Colour ramp (vertex colours of the output): viridis through 5 stops (dark purple 0, blue, green,
// light green, yellow 1) of t = min(grad_mag / scale, 1); scale = --ramp-scale, or by default the 99th
// percentile of the non-zero magnitudes (robust to a few huge values); it is printed and written as the
// PLY comment "mneu grad ramp viridis scale S".
// --trace FILE writes the tape trace of the step's backward passes (autodiff/trace.hpp).
#include <algorithm>
#include <cmath>
#include <cstdio>

#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include <mneu/autodiff/trace.hpp>
#include <mneu/core/atomic_file.hpp>
#include <mneu/extract/space.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/optim/colour_editor.hpp>
#include <mneu/optim/edit.hpp>
#include <mneu/optim/geometry_editor.hpp>
#include "bind.hpp"
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"

namespace mneu::cli {
namespace grad_cmd {  // named: the CLI is a unity build

using Eigen::Index;
using nlohmann::json;

struct Opts {
  ModelArg model;
  std::string target, source, out, mode = "geometry", trace, space = "world", up = "file";
  // The edit's own options with the library's defaults (the options bind to their fields), so the step
  // shown is `mneu edit`'s first with the same options: the first depth of its schedule, its loss, its
  // octree, its colour pairs and cameras.
  optim::GeometryEditOptions geometry;
  int octree_depth = optim::GeometryEditOptions{}.depths.front();
  optim::ColourEditOptions colour;
  EditMatchOptions match;
  int views = optim::kEditViews;
  UpAxis up_out = UpAxis::Z;  // resolved in run()
  double ramp_scale = 0;
  bool json = false, force = false;
};

const char* kGeometryNames[3] = {"gx", "gy", "gz"};
const char* kColourNames[3] = {"gr", "gg", "gb"};

Eigen::Vector3f viridis(double t) {
  static const float stops[5][3] = {{0.267f, 0.005f, 0.329f}, {0.229f, 0.322f, 0.546f}, {0.128f, 0.567f, 0.551f},
                                    {0.369f, 0.789f, 0.383f}, {0.993f, 0.906f, 0.144f}};
  t = std::clamp(std::isfinite(t) ? t : 1.0, 0.0, 1.0) * 4;
  const int i = std::min(int(t), 3);
  const float f = float(t - i);
  return {stops[i][0] * (1 - f) + stops[i + 1][0] * f, stops[i][1] * (1 - f) + stops[i + 1][1] * f,
          stops[i][2] * (1 - f) + stops[i + 1][2] * f};
}

double ramp_scale(const std::vector<float>& mag, double given) {
  if (given > 0) return given;
  std::vector<float> nz;
  for (float m : mag)
    if (m > 0 && std::isfinite(m)) nz.push_back(m);
  if (nz.empty()) return 1;
  const std::size_t k = std::min(nz.size() - 1, std::size_t(0.99 * double(nz.size())));
  std::nth_element(nz.begin(), nz.begin() + std::ptrdiff_t(k), nz.end());
  return nz[k] > 0 ? nz[k] : 1;
}

// Adds the vector, its magnitude and the ramp colours to m.
double attach(Mesh& m, const Tensorf& G, const char* const names[3], double given_scale) {
  std::vector<float> mag(std::size_t(G.rows()));
  for (int c = 0; c < 3; ++c) {
    std::vector<float> v(std::size_t(G.rows()));
    for (Index i = 0; i < G.rows(); ++i) v[std::size_t(i)] = G(i, c);
    m.scalars.emplace_back(names[c], std::move(v));
  }
  for (Index i = 0; i < G.rows(); ++i) mag[std::size_t(i)] = G.row(i).norm();
  const double s = ramp_scale(mag, given_scale);
  m.C.resize(G.rows(), 4);
  for (Index i = 0; i < G.rows(); ++i) {
    m.C.row(i).head<3>() = viridis(double(mag[std::size_t(i)]) / s).transpose();
    m.C(i, 3) = 1;
  }
  m.scalars.emplace_back("grad_mag", std::move(mag));
  char buf[128];
  std::snprintf(buf, sizeof buf, "mneu grad ramp viridis scale %.9g", s);
  m.comments.push_back(buf);
  return s;
}

json param_table(const NeusModel& model, const std::vector<ad::Var<float>>& params, const std::vector<Tensorf>& grads) {
  json rows = json::array();
  for (std::size_t k = 0; k < params.size(); ++k) {
    const auto& p = params[k];
    rows.push_back({{"name", p.name()},
                    {"shape", {p.rows(), p.cols()}},
                    {"norm", double(p.value().norm())},
                    {"grad_norm", double(grads[k].norm())},
                    {"grad_max_abs", grads[k].size() ? double(grads[k].cwiseAbs().maxCoeff()) : 0.0},
                    {"finite", grads[k].allFinite()}});
  }
  return rows;
}

void print_table(const json& rows) {
  std::printf("%-34s %11s %12s %12s %12s\n", "parameter", "shape", "|param|", "|dL/dparam|", "max |dL/d|");
  double total = 0;
  for (const auto& r : rows) {
    char shape[32];
    std::snprintf(shape, sizeof shape, "%lldx%lld", (long long)r["shape"][0].get<long long>(), (long long)r["shape"][1].get<long long>());
    std::printf("%-34s %11s %12.4e %12.4e %12.4e%s\n", r["name"].get<std::string>().c_str(), shape, r["norm"].get<double>(),
                r["grad_norm"].get<double>(), r["grad_max_abs"].get<double>(), r["finite"].get<bool>() ? "" : "  NON-FINITE");
    total += r["grad_norm"].get<double>() * r["grad_norm"].get<double>();
  }
  std::printf("%-34s %11s %12s %12.4e\n", "total", "", "", std::sqrt(total));
}

// Rotates positions and per-vertex vectors into the written axes and records them.
void to_up(Mesh& m, Tensorf& G, UpAxis up) {
  if (up == UpAxis::Y) {
    const Eigen::Matrix3f R = up_rotation(UpAxis::Y).topLeftCorner<3, 3>().cast<float>();
    m.V = (m.V * R.transpose()).eval();
    G = (G * R.transpose()).eval();
  }
  tag_up(m, up);
}

// The world or NeuS frame of the written mesh.
void to_space(Mesh& m, const std::string& space, const Eigen::Matrix4d& S) {
  if (space == "world") {
    transform_mesh(m, S);
    tag_space(m, "world", S);
  } else {
    tag_space(m, "neus", S);
  }
}

std::vector<Tensorf> collect(const std::vector<ad::Var<float>>& params) {
  std::vector<Tensorf> grads;
  for (const auto& p : params)
    grads.push_back(p.grad().defined() ? p.grad().value() : Tensorf(Tensorf::Zero(p.rows(), p.cols())));
  return grads;
}

// The geometry edit's first step (optim/geometry_editor.hpp) at --octree-depth.
Mesh geometry_step(const Opts& o, const Globals& g, NeusModel& model, const Mesh& source, const Mesh& target,
                   ad::Trace& trace, json& report, json& table) {
  for (Index i = 0; i < target.V.rows(); ++i)
    if ((target.V.row(i).array().abs() > 1.f).any())
      throw Error(o.target, "vertex " + std::to_string(i), "lies outside the editable box [-1, 1]^3 (NeuS space)");
  optim::GeometryEditOptions eo = o.geometry;
  eo.depths = {o.octree_depth};
  eo.seed = g.seed;
  eo.backprop_nodes = 0;  // the exact gradient, every crossing node (an edit samples them: GeometryEditOptions)
  optim::GeometryEditor editor(model, source, target, eo);
  editor.set_depth(o.octree_depth);
  optim::GeometryStep st;
  {
    ad::TraceScope ts(trace);
    st = editor.step(false);
  }
  table = param_table(model, editor.params(), st.grads);
  Mesh out;
  out.V = st.mesh.V;
  out.F = st.mesh.F;
  to_space(out, o.space, model.config().scale_mat);
  Tensorf G = st.dV;
  if (o.space == "world") {
    const Eigen::Matrix3d A = model.config().scale_mat.topLeftCorner<3, 3>();
    const Eigen::Matrix3f AinvT = A.inverse().transpose().cast<float>();
    for (Index i = 0; i < G.rows(); ++i) G.row(i) = (AinvT * st.dV.row(i).transpose()).transpose();
  }
  to_up(out, G, o.up_out);
  report["ramp_scale"] = attach(out, G, kGeometryNames, o.ramp_scale);
  out.comments.push_back("mneu grad mode geometry: gx gy gz = dL/dvertex in this file's coordinates, L = Chamfer_mean + " +
                         std::to_string(eo.eikonal_weight) + " Eikonal");
  report["loss"] = {{"chamfer", st.chamfer}, {"eikonal", st.eikonal}, {"preserve", st.preserve}, {"total", st.loss}};
  report["octree"] = {{"depth", o.octree_depth}, {"nodes", editor.grid().stats.nodes}, {"tets", editor.grid().stats.tets}};
  report["vertices"] = st.mesh.V.rows();
  report["max_grad_mag"] = st.dV.rows() ? double(st.dV.rowwise().norm().maxCoeff()) : 0.0;
  return out;
}

// The colour edit's first step (optim/colour_editor.hpp): painted vertices as `mneu edit` finds them
// against --source, or every vertex without one.
Mesh colour_step(const Opts& o, const Globals& g, NeusModel& model, const Mesh& source, const Mesh& target,
                 ad::Trace& trace, json& report, json& table) {
  if (!target.has_colors()) throw Error(o.target, "", "has no vertex colours: --mode color needs a painted mesh");
  std::vector<std::uint8_t> painted(std::size_t(target.V.rows()), 1);
  if (source.V.rows() > 0) painted = classify_edit(source, target, o.match).painted;
  optim::ColourEditOptions co = o.colour;
  co.seed = g.seed;
  optim::ColourEditor editor(model, target, painted, optim::edit_sphere_cameras(o.views), co);
  optim::ColourStep st;
  {
    ad::TraceScope ts(trace);
    st = editor.step(false);
  }
  table = param_table(model, editor.params(), st.grads);
  // dL/d(colour) per vertex: the sum over the batch's pairs of that vertex.
  Tensorf G = Tensorf::Zero(target.V.rows(), 3);
  std::vector<float> views(std::size_t(target.V.rows()), 0.f);
  for (std::size_t b = 0; b < st.batch.size(); ++b) {
    const Index v = editor.pair_vertex(st.batch[b]);
    G.row(v) += st.d_rgb.row(Index(b));
    views[std::size_t(v)] += 1;
  }
  Mesh out;
  out.V = target.V;
  out.F = target.F;
  to_space(out, o.space, model.config().scale_mat);
  to_up(out, G, o.up_out);
  report["ramp_scale"] = attach(out, G, kColourNames, o.ramp_scale);
  out.scalars.emplace_back("views", views);
  out.comments.push_back("mneu grad mode color: gr gg gb = dL/d(rendered colour) summed over the step's pairs, L = " +
                         std::to_string(co.loss_weight) + " mean over the batch's " +
                         (co.loss == optim::ColourLoss::Pair ? "pairs" : "vertices") + " of (colour - target)^2");
  const auto seen = std::count_if(views.begin(), views.end(), [](float v) { return v > 0; });
  report["loss"] = {{"color", st.loss}};
  report["pairs"] = {{"visible", editor.report().pairs}, {"used", editor.report().supervised_pairs},
                     {"batch", st.batch.size()}, {"vertices_seen", seen}};
  report["vertices"] = target.V.rows();
  report["max_grad_mag"] = G.rows() ? double(G.rowwise().norm().maxCoeff()) : 0.0;
  return out;
}

void print_summary(const Opts& o, const json& report) {
  if (o.mode == "geometry")
    std::printf("one geometry step: Chamfer %.6e, Eikonal %.6e (weight %g), preservation %.6e; %lld vertices, max |dL/dV| %.4e\n",
                report["loss"]["chamfer"].get<double>(), report["loss"]["eikonal"].get<double>(), double(o.geometry.eikonal_weight),
                report["loss"]["preserve"].get<double>(), (long long)report["vertices"].get<long long>(),
                report["max_grad_mag"].get<double>());
  else
    std::printf("one colour step: L %.6e over %lld seen vertices (%zu pairs in the batch); max |dL/dc| %.4e\n",
                report["loss"]["color"].get<double>(), (long long)report["pairs"]["vertices_seen"].get<long long>(),
                report["pairs"]["batch"].get<std::size_t>(), report["max_grad_mag"].get<double>());
}

int run(Opts o, const Globals& g) {
  Outputs outs({o.model.path, o.model.scale_mat, o.target, o.source}, o.force);
  outs.file(o.out, OutKind::Mesh);
  if (!o.trace.empty()) outs.file(o.trace, OutKind::Text, "--trace");
  NeusModel model = o.model.load(g);
  const Eigen::Matrix4d S = model.config().scale_mat;
  const UpAxis up_arg = parse_up_axis(o.up);
  Mesh target = read_mesh(o.target);
  Mesh source;
  if (!o.source.empty()) {
    source = read_mesh(o.source);
    inherit_frame(target, source);  // a target saved by another tool lost mneu's comments
    to_neus_space(source, S, o.source);
    validate_mesh(source, o.source);
  }
  // The written mesh's axes: --up, else the target's own (its comment, else the source's).
  o.up_out = up_arg != UpAxis::FromFile ? up_arg : mesh_up(target, o.target);
  to_neus_space(target, S, o.target, up_arg);
  validate_mesh(target, o.target);
  outs.create_folders();
  ad::Trace trace;
  json report{{"mode", o.mode}, {"model", o.model.path}, {"target", o.target}};
  json table;
  const Mesh out = o.mode == "geometry" ? geometry_step(o, g, model, source, target, trace, report, table)
                                        : colour_step(o, g, model, source, target, trace, report, table);
  const double scale_used = report["ramp_scale"].get<double>();
  report.erase("ramp_scale");
  report["ramp"] = {{"name", "viridis"}, {"scale", scale_used}};
  report["params"] = table;
  report["trace"] = {{"passes", trace.passes}, {"entries", trace.entries.size()}, {"first_nonfinite_adjoint", trace.first_nonfinite_adjoint()}};
  write_ply(o.out, out);
  if (!o.trace.empty()) write_file_atomic(o.trace, trace.to_text());
  if (o.json) {
    std::printf("%s\n", report.dump(2).c_str());
  } else {
    print_summary(o, report);
    print_table(table);
    std::printf("colour ramp: viridis of grad_mag / %.4e (clamped at 1)\n", scale_used);
    if (trace.first_nonfinite_adjoint() >= 0) std::printf("warning: non-finite adjoint in the trace (entry %ld)\n", trace.first_nonfinite_adjoint());
  }
  std::printf("wrote %s%s%s\n", o.out.c_str(), o.trace.empty() ? "" : " and ", o.trace.c_str());
  return 0;
}

void declare(CLI::App& sub, Opts& o) {
  bind_model(sub, o.model);
  opt(sub, "--source", o.source, "the mesh before the edit (refines the octree as in mneu edit)");
  opt(sub, "--target", o.target, "the edited mesh (.ply or .obj)").required();
  opt(sub, "-o,--output", o.out, "PLY to write: the mesh with gradient scalars and ramp colours").required();
  opt(sub, "--mode", o.mode, "geometry (Chamfer + Eikonal) or color (vertex colour L2)")
      .choices({{"geometry"}, {"color", {"colour"}}});
  flag(sub, "--force", o.force, "overwrite existing outputs");
  flag(sub, "--json", o.json, "print the report (losses, parameter table) as JSON");
  opt(sub, "--trace", o.trace, "write the tape trace of the step's backward passes here");
  const std::string ge = "Geometry";
  opt(sub, "--octree-depth", o.octree_depth, "octree depth of the step (the first of mneu edit's --octree-depths)")
      .range(1, 11).group(ge);
  bind_geometry_loss(sub, o.geometry, ge);
  bind_geometry_octree(sub, o.geometry, ge);
  const std::string c = "Colour";
  bind_edit_views(sub, o.views, c);
  bind_colour_loss(sub, o.colour, c);
  bind_edit_match(sub, o.match, c);
  const std::string w = "Written mesh";
  opt(sub, "--up", o.up, "axes of the target (read) and of the written mesh: file (the target's mneu comment, else "
      "the source's), z, or y").choices({{"file"}, {"z"}, {"y"}}).group(w);
  opt(sub, "--space", o.space, "coordinates of the written mesh and gradient: world (scale_mat) or neus")
      .choices({{"world"}, {"neus"}}).group(w);
  opt(sub, "--ramp-scale", o.ramp_scale, "grad_mag mapped to the top of the ramp (0: 99th percentile)").min(0).group(w);
  examples(sub, {"mneu grad model.safetensors --source source.ply --target edited.ply --octree-depth 6 -o grad.ply",
                 "mneu grad model.safetensors --source source.ply --target painted.ply --mode color -o cgrad.ply --json",
                 "mneu grad model.safetensors --source source.ply --target painted.ply --mode color --color-tol 0.01 "
                 "--color-loss vertex -o cgrad.ply",
                 "mneu grad model.safetensors --target edited.ply -o grad.ply --trace trace.txt"});
}

Register reg("grad", "one editing step's gradient: per-vertex dL/dvertex (or dL/dcolour) on the mesh, norms per parameter, tape trace",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               declare(sub, *o);
               return [o, &g] { return run(*o, g); };
             });

}  // namespace grad_cmd
}  // namespace mneu::cli
