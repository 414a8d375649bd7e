// mneu grad: the gradient of ONE editing step, as per-vertex data on a mesh and per-parameter norms.
//
// --mode geometry (optim/geometry_edit.hpp, first step at --octree-depth): an octree built from the
// source and target vertices, marching tets on the SDF at its nodes, and
//   L = Chamfer_mean(extracted vertices V, target samples) + eikonal * mean((|grad f| - 1)^2)
// (Eikonal at --eikonal-points target samples, as the edit's first iteration draws them). The edit's
// preservation term (--preserve) is zero with zero gradient at the first step, so this is its gradient.
// The output is the extracted mesh with per-vertex scalars gx gy gz = dL/dV (in the coordinates of the
// written file: NeuS space with --space neus; world: A^-T dL/dV_neus for scale_mat's 3x3 part A) and
// grad_mag = |dL/dV|. The parameter table is that of the SDF network (the only one the edit trains).
//
// --mode color (optim/colour_edit.hpp): the visible (vertex, camera) pairs of colour extraction over
// --views cameras (at most --pairs of them, evenly spaced over the list), rendered with the tape; the
// extracted colour c_v of a vertex is the mean of its pairs' colours and
//   L = color_weight * mean over seen vertices and channels of (c_v - target colour_v)^2.
// The output is the target mesh with gr gg gb = dL/dc_v (zero for vertices no selected pair sees),
// grad_mag = |dL/dc_v| and views (pairs per vertex); the table is that of the colour network.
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

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/autodiff/trace.hpp>
#include <mneu/core/atomic_file.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/mesh/chamfer.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/kdtree.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/mesh/sample.hpp>
#include <mneu/extract/space.hpp>
#include <mneu/optim/train_only.hpp>
#include <mneu/octree/octree.hpp>
#include <mneu/octree/octree_tets.hpp>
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
  int octree_depth = 7, octree_k = 8, octree_band = 1;
  long samples = 100000;
  int eikonal_points = 4096;
  float eikonal = 1e-4f;
  int views = 32, pairs = 512;
  float color_weight = 0.2f;
  double ramp_scale = 0;
  bool json = false, force = false;
};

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
double attach(Mesh& m, const Tensorf& G, const char* names[3], double given_scale) {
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

int run(const Opts& o, const Globals& g) {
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
  const UpAxis up_out = up_arg != UpAxis::FromFile ? up_arg : mesh_up(target, o.target);
  to_neus_space(target, S, o.target, up_arg);
  validate_mesh(target, o.target);
  outs.create_folders();
  // Rotates positions and per-vertex vectors into the written axes and records them.
  auto to_up = [&](Mesh& m, Tensorf& G) {
    if (up_out == UpAxis::Y) {
      const Eigen::Matrix3f R = up_rotation(UpAxis::Y).topLeftCorner<3, 3>().cast<float>();
      m.V = (m.V * R.transpose()).eval();
      G = (G * R.transpose()).eval();
    }
    tag_up(m, up_out);
  };
  ad::Trace trace;
  json report{{"mode", o.mode}, {"model", o.model.path}, {"target", o.target}};
  Mesh out;
  const char* gnames[3] = {"gx", "gy", "gz"};
  const char* cnames[3] = {"gr", "gg", "gb"};
  json table;
  double scale_used = 0;
  if (o.mode == "geometry") {
    for (Index i = 0; i < target.V.rows(); ++i)
      if ((target.V.row(i).array().abs() > 1.f).any())
        throw Error(o.target, "vertex " + std::to_string(i), "lies outside the editable box [-1, 1]^3 (NeuS space)");
    OctreeOptions oo;
    oo.max_depth = o.octree_depth;
    oo.min_points = o.octree_k;
    oo.band = o.octree_band;
    std::vector<const Tensorf*> sets{&target.V};
    if (!o.source.empty()) sets.insert(sets.begin(), &source.V);
    const Octree tree = Octree::build(sets, oo, Eigen::Vector3d::Constant(-1.0), 2.0);
    OctreeStats st;
    const TetMesh tm = octree_tets(tree, &st);
    const std::vector<float> values = evaluate_nodes(model, tm.nodes);
    const MarchingTetsResult r = marching_tets(tm, values.data(), 0.f);
    if (r.V.rows() == 0) throw Error(o.model.path, "", "the field has no surface inside the octree of depth " + std::to_string(o.octree_depth));
    const Tensorf samples = o.samples > 0 ? sample_surface(target, o.samples, g.seed + 1) : target.V;
    const KdTree<float> kd(samples, "target samples");
    optim::TrainOnly only(model, NeusModel::kSdf);
    model.params().zero_grad();
    Tensorf dV;
    float chamfer_v = 0, eik_v = 0;
    {
      ad::TraceScope ts(trace);
      const ad::Var<float> V = ad::param(Tensorf(r.V), "vertices");
      const ad::Var<float> L = chamfer(V, ad::constant(samples), kd, ChamferReduction::Mean);
      chamfer_v = L.item();
      dV = ad::grad(std::vector<ad::Var<float>>{L}, std::vector<ad::Var<float>>{V})[0].value();
      const SparseNodeGrad ng = marching_tets_backward(tm, values.data(), 0.f, r, dV);
      backprop_nodes(model, ng, [&](std::int64_t i) { return Eigen::Vector3f(tm.nodes.row(i).transpose()); });
      // The Eikonal points of the edit's first iteration (optim/geometry_edit.cpp, it = 0).
      Tensorf P(o.eikonal_points, 3);
      std::uint64_t s = g.seed * 0x9E3779B97F4A7C15ull + 1;
      for (int i = 0; i < o.eikonal_points; ++i) {
        s ^= s >> 31;
        s *= 0x94D049BB133111EBull;
        s ^= s >> 29;
        P.row(i) = samples.row(Index(s % std::uint64_t(samples.rows())));
      }
      const SdfOutput so = model.sdf_forward(ad::constant(P), true);
      const ad::Var<float> eik = eikonal_loss(so.gradient);
      eik_v = eik.item();
      ad::backward(ad::scale(eik, o.eikonal));
    }
    const std::vector<ad::Var<float>> params = model.group(NeusModel::kSdf);
    std::vector<Tensorf> grads;
    for (const auto& p : params)
      grads.push_back(p.grad().defined() ? p.grad().value() : Tensorf(Tensorf::Zero(p.rows(), p.cols())));
    table = param_table(model, params, grads);
    out.V = r.V;
    out.F = r.F;
    Tensorf G = dV;
    if (o.space == "world") {
      transform_mesh(out, S);
      tag_space(out, "world", S);
      const Eigen::Matrix3d A = S.topLeftCorner<3, 3>();
      const Eigen::Matrix3f AinvT = A.inverse().transpose().cast<float>();
      for (Index i = 0; i < G.rows(); ++i) G.row(i) = (AinvT * dV.row(i).transpose()).transpose();
    } else {
      tag_space(out, "neus", S);
    }
    to_up(out, G);
    scale_used = attach(out, G, gnames, o.ramp_scale);
    out.comments.push_back("mneu grad mode geometry: gx gy gz = dL/dvertex in this file's coordinates, L = Chamfer_mean + " +
                           std::to_string(o.eikonal) + " Eikonal");
    report["loss"] = {{"chamfer", chamfer_v}, {"eikonal", eik_v}, {"total", chamfer_v + o.eikonal * eik_v}};
    report["octree"] = {{"depth", o.octree_depth}, {"nodes", st.nodes}, {"tets", st.tets}};
    report["vertices"] = r.V.rows();
    report["max_grad_mag"] = dV.rows() ? double(dV.rowwise().norm().maxCoeff()) : 0.0;
  } else {
    if (!target.has_colors()) throw Error(o.target, "", "has no vertex colours: --mode color needs a painted mesh");
    const std::vector<Camera> cams = sphere_cameras(o.views, 2.5, 256, 256, 0.9);
    ColourExtractionOptions co;
    co.render.perturb = false;
    const Tensorf N = vertex_normals(target);
    const VisiblePairs vp = visible_pairs(model, target.V, N, cams, co);
    if (vp.vertex.empty()) throw Error(o.target, "", "no camera sees any vertex (normal, frustum and depth tests)");
    const std::size_t np = std::min<std::size_t>(vp.vertex.size(), std::size_t(std::max(o.pairs, 1)));
    Tensorf rays(Index(np), 6);
    std::vector<Index> slot_of_pair(np), vertex_of_slot;
    std::vector<Index> slot(std::size_t(target.V.rows()), -1);
    for (std::size_t k = 0; k < np; ++k) {
      const std::size_t src = k * vp.vertex.size() / np;  // evenly spaced over the pairs
      rays.row(Index(k)) = vp.rays.row(Index(src));
      const Index v = vp.vertex[src];
      if (slot[std::size_t(v)] < 0) {
        slot[std::size_t(v)] = Index(vertex_of_slot.size());
        vertex_of_slot.push_back(v);
      }
      slot_of_pair[k] = slot[std::size_t(v)];
    }
    const Index ns = Index(vertex_of_slot.size());
    Tensorf inv_count(ns, 3), T(ns, 3);
    std::vector<float> views(std::size_t(target.V.rows()), 0.f);
    for (std::size_t k = 0; k < np; ++k) views[std::size_t(vertex_of_slot[std::size_t(slot_of_pair[k])])] += 1;
    for (Index s = 0; s < ns; ++s) {
      inv_count.row(s).setConstant(1.f / views[std::size_t(vertex_of_slot[std::size_t(s)])]);
      T.row(s) = target.C.row(vertex_of_slot[std::size_t(s)]).head<3>();
    }
    optim::TrainOnly only(model, NeusModel::kColor);
    const std::vector<ad::Var<float>> params = model.group(NeusModel::kColor);
    std::vector<Tensorf> grads;
    Tensorf dC;
    float loss_v = 0;
    {
      ad::TraceScope ts(trace);
      const TrainRender tr = render_rays_train(model, rays, co.render, g.seed);
      const ad::Var<float> C = ad::mul(ad::scatter_add_rows(tr.rgb, slot_of_pair, ns), ad::constant(inv_count));
      const ad::Var<float> L = ad::scale(ad::mean(ad::square(ad::sub(C, ad::constant(T)))), o.color_weight);
      loss_v = L.item();
      std::vector<ad::Var<float>> wrt{C};
      wrt.insert(wrt.end(), params.begin(), params.end());
      const auto gr = ad::grad(std::vector<ad::Var<float>>{L}, wrt);
      dC = gr[0].value();
      for (std::size_t k = 0; k < params.size(); ++k) grads.push_back(gr[k + 1].value());
    }
    table = param_table(model, params, grads);
    Tensorf G(target.V.rows(), 3);
    G.setZero();
    for (Index s = 0; s < ns; ++s) G.row(vertex_of_slot[std::size_t(s)]) = dC.row(s);
    out.V = target.V;
    out.F = target.F;
    if (o.space == "world") {
      transform_mesh(out, S);
      tag_space(out, "world", S);
    } else {
      tag_space(out, "neus", S);
    }
    to_up(out, G);
    scale_used = attach(out, G, cnames, o.ramp_scale);
    out.scalars.emplace_back("views", views);
    out.comments.push_back("mneu grad mode color: gr gg gb = dL/d(extracted colour), L = " + std::to_string(o.color_weight) +
                           " mean (colour - target)^2 over seen vertices");
    report["loss"] = {{"color", loss_v}};
    report["pairs"] = {{"visible", vp.vertex.size()}, {"used", np}, {"vertices_seen", ns}};
    report["vertices"] = target.V.rows();
    report["max_grad_mag"] = G.rows() ? double(G.rowwise().norm().maxCoeff()) : 0.0;
  }
  report["ramp"] = {{"name", "viridis"}, {"scale", scale_used}};
  report["params"] = table;
  report["trace"] = {{"passes", trace.passes}, {"entries", trace.entries.size()}, {"first_nonfinite_adjoint", trace.first_nonfinite_adjoint()}};
  write_ply(o.out, out);
  if (!o.trace.empty()) write_file_atomic(o.trace, trace.to_text());
  if (o.json) {
    std::printf("%s\n", report.dump(2).c_str());
  } else {
    if (o.mode == "geometry")
      std::printf("one geometry step: Chamfer %.6e, Eikonal %.6e (weight %g); %lld vertices, max |dL/dV| %.4e\n",
                  report["loss"]["chamfer"].get<double>(), report["loss"]["eikonal"].get<double>(), double(o.eikonal),
                  (long long)report["vertices"].get<long long>(), report["max_grad_mag"].get<double>());
    else
      std::printf("one colour step: L %.6e over %lld seen vertices (%zu pairs); max |dL/dc| %.4e\n",
                  report["loss"]["color"].get<double>(), (long long)report["pairs"]["vertices_seen"].get<long long>(),
                  report["pairs"]["used"].get<std::size_t>(), report["max_grad_mag"].get<double>());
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
  opt(sub, "--octree-depth", o.octree_depth, "octree depth of the extraction").range(1, 11).group(ge);
  opt(sub, "--octree-k", o.octree_k, "a cell holding at least K mesh vertices splits").min(1).group(ge);
  opt(sub, "--octree-band", o.octree_band, "rings of full-depth cells around the cells holding vertices").min(0).group(ge);
  opt(sub, "--target-samples", o.samples, "area-uniform target samples (0: the target's vertices)").min(0).group(ge);
  opt(sub, "--eikonal", o.eikonal, "Eikonal loss weight").min(0).group(ge);
  opt(sub, "--eikonal-points", o.eikonal_points, "Eikonal points").min(1).group(ge);
  const std::string c = "Colour";
  opt(sub, "--views", o.views, "cameras on a sphere of radius 2.5").min(1).group(c);
  opt(sub, "--pairs", o.pairs, "at most this many visible (vertex, camera) pairs, rendered with the tape").min(1).group(c);
  opt(sub, "--color-weight", o.color_weight, "loss weight").min(0).group(c);
  const std::string w = "Written mesh";
  opt(sub, "--up", o.up, "axes of the target (read) and of the written mesh: file (the target's mneu comment, else "
      "the source's), z, or y").choices({{"file"}, {"z"}, {"y"}}).group(w);
  opt(sub, "--space", o.space, "coordinates of the written mesh and gradient: world (scale_mat) or neus")
      .choices({{"world"}, {"neus"}}).group(w);
  opt(sub, "--ramp-scale", o.ramp_scale, "grad_mag mapped to the top of the ramp (0: 99th percentile)").min(0).group(w);
  examples(sub, {"mneu grad model.safetensors --source source.ply --target edited.ply --octree-depth 6 -o grad.ply",
                 "mneu grad model.safetensors --source source.ply --target painted.ply --mode color -o cgrad.ply --json",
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
