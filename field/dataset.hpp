#pragma once
// field/dataset.hpp: posed images for training, read from and written to disk.
//
// Cameras in a Dataset are always in NeuS space (the object inside the unit sphere); scale_mat maps NeuS
// space to the dataset's world (world = scale_mat * neus, as NeuS's cameras_sphere.npz defines it), so a
// mesh extracted in NeuS space goes back to the world with scale_mat.
//
// Formats:
//  - NeRF-synthetic (Blender): read_nerf_synthetic / write_nerf_synthetic, this file.
//  - NeuS / IDR (cameras_sphere.npz, image/, mask/): field/dataset_neus.cpp (declared there by its author).
//  - The built-in procedural scene: make_scene_dataset / write_scene_dataset (NeRF-synthetic on disk).
#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include <mneu/core/image.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/scene.hpp>

namespace mneu {

struct Dataset {
  std::vector<Camera> cameras;  // NeuS space, OpenCV axes
  // One per camera, RGB or RGBA, 8-bit display colours. The procedural scene writes round(255 * albedo),
  // so byte / 255 recovers its albedo to 0.5/255 (NeuS's own loader divides by 256 instead).
  std::vector<Image8> images;
  std::vector<Image8> masks;    // empty, or one per image: 1 channel, 255 = object
  Eigen::Matrix4d scale_mat = Eigen::Matrix4d::Identity();  // NeuS space -> world (similarity)
  std::string kind;                // "nerf_synthetic", "scene", "neus", ...
  std::vector<std::string> names;  // empty, or one per image: the file it came from (for messages)
};

// Camera poses between spaces for a similarity scale_mat = [s R0 | t] (s > 0, R0 a rotation):
// centre' = scale_mat * centre and rotation' = R0 * rotation, so that c2w stays rigid. Intrinsics do not
// change (rays are the same lines, lengths scaled by s). Throw Error if scale_mat is not a similarity.
Eigen::Matrix4d pose_neus_to_world(const Eigen::Matrix4d& scale_mat, const Eigen::Matrix4d& c2w_neus);
Eigen::Matrix4d pose_world_to_neus(const Eigen::Matrix4d& scale_mat, const Eigen::Matrix4d& c2w_world);

// The normalization used when a transforms file does not carry its own ("mneu_scale_mat"), from world
// camera-to-world poses in OpenCV axes (+z forward):
// centre = the least-squares point nearest to all optical axes (the cameras' common look-at point),
// scale = mean camera distance to that centre / kNeusCameraDistance; scale_mat = [scale I | centre].
// For NeRF-synthetic (cameras at 4.03 looking at the origin) this is a pure scale by 1.61: the world
// ball of radius 1.61 around the origin becomes the unit sphere (the objects' nominal box [-1.5, 1.5]^3
// has its corners outside it; geometry there is left to NeuS's background model), and the cameras sit
// at distance 2.5, as make_scene_dataset places them. Scale-free: a capture in millimetres
// or off the origin normalizes the same. Throws Error if the optical axes are (nearly) parallel
// (forward-facing captures have no common look-at point and are unsupported).
inline constexpr double kNeusCameraDistance = 2.5;
Eigen::Matrix4d estimate_scale_mat(const std::vector<Eigen::Matrix4d>& c2w_world);

// Reads <dir>/transforms_<split>.json: camera_angle_x (or instant-ngp's fl_x, fl_y, cx, cy when present),
// frames[i].file_path relative to dir (".png" appended when it has no extension) and
// frames[i].transform_matrix (4x4 camera-to-world, OpenGL axes). fx = fy = 0.5 W / tan(0.5 camera_angle_x),
// cx = W/2, cy = H/2. RGBA images keep their alpha and give masks = alpha; RGB images give no masks.
// World -> NeuS by "mneu_scale_mat" (world = M * neus) if the file has it, else estimate_scale_mat.
// Throws Error naming the file (and the frame) on: a missing or malformed transforms file (with the JSON
// error's byte offset), missing keys, a missing or unreadable image, sizes or channel counts that differ
// between frames, grey images, a transform matrix that is singular or not rigid.
Dataset read_nerf_synthetic(const std::string& dir, const std::string& split = "train");

// NeuS / IDR format (field/dataset_neus.cpp): <dir>/cameras_sphere.npz with world_mat_i and scale_mat_i,
// image/*.png and mask/*.png sorted by name. P = (world_mat @ scale_mat)[:3, :4] is decomposed into K and
// camera-to-world (OpenCV axes) as the reference does (cv2.decomposeProjectionMatrix, K / K[2,2]);
// cameras are therefore in NeuS space and scale_mat_0 maps NeuS space to world. Skew in K is dropped
// (Camera has none); a singular or non-finite P is an Error naming the matrix.
Dataset read_neus_dataset(const std::string& dir);
// One of the two, by what the folder holds (transforms_<split>.json or cameras_sphere.npz).
Dataset read_dataset(const std::string& dir, const std::string& split = "train");

// The cameras of a dataset without its images: what colour extraction and colour editing need (rays from
// the camera origins the scene was photographed from). masks: empty (no camera has one), or one per
// camera, 1 channel, 255 = object; an empty mask (width 0) marks a camera without one, such as a camera
// added for augmentation.
struct CameraSet {
  std::vector<Camera> cameras;  // NeuS space, OpenCV axes
  std::vector<Image8> masks;
  Eigen::Matrix4d scale_mat = Eigen::Matrix4d::Identity();  // NeuS space -> the dataset's world
  std::string kind;             // as Dataset::kind
  std::string dir;              // the folder it came from (for messages), or empty

  bool has_mask(std::size_t i) const { return i < masks.size() && masks[i].width > 0; }
  // Whether camera i's mask holds the object (> 127) at the pixel nearest to px, in Camera::project's
  // pixel coordinates; false outside the image, true for a camera without a mask.
  bool in_mask(std::size_t i, const Eigen::Vector2d& px) const;
  // Appends a camera without a mask (masks, if any, stay one per camera).
  void add(const Camera& c);
};

// The cameras (and masks) of a NeRF-synthetic folder (transforms_<split>.json: masks from RGBA alpha) or
// of a NeuS/IDR folder (cameras_sphere.npz: mask/*.png where present; image sizes from the PNG headers of
// image/*.png, which are not decoded), by what the folder holds, as read_dataset. The same checks and
// Errors as the dataset readers.
CameraSet read_cameras(const std::string& dir, const std::string& split = "train");
// The cameras and masks of a loaded dataset.
CameraSet camera_set(const Dataset& ds);

// K (3 x 3, K(2,2) = 1) and camera-to-world from a 3 x 4 projection matrix; throws Error if singular.
void decompose_projection(const Eigen::Matrix<double, 3, 4>& P, Eigen::Matrix3d& K, Eigen::Matrix4d& c2w,
                          const std::string& what);

// Writes <dir>/<split>/r_<i>.png and <dir>/transforms_<split>.json (creating directories), every file
// atomically, the JSON last so that it never names an image not yet written. Images with masks are
// written as RGBA with alpha = mask. Poses go to the world with scale_mat, which is stored as
// "mneu_scale_mat" so that read_nerf_synthetic returns the same NeuS space. Throws Error if the cameras
// do not share NeRF-synthetic intrinsics (one fov, fx = fy, principal point at the image centre) or
// sizes disagree.
void write_nerf_synthetic(const std::string& dir, const Dataset& ds, const std::string& split = "train");

struct SceneDatasetOptions {
  double radius = kNeusCameraDistance;  // camera distance from the origin, NeuS units
  double fov_x = 0.9;  // radians: the whole unit sphere in view, the object (r <= 0.68) about half the width
  bool white_background = false;
  Eigen::Matrix4d scale_mat = Eigen::Matrix4d::Identity();  // world of the written files
};

// Renders the scene from the given cameras (NeuS space): RGBA images (render_scene) and their masks.
Dataset make_scene_dataset(const ProceduralScene& scene, const std::vector<Camera>& cameras,
                           const SceneDatasetOptions& opt = {});
// `views` cameras on a Fibonacci sphere of opt.radius, its azimuth phase drawn from `seed`.
Dataset make_scene_dataset(const ProceduralScene& scene, int views, int width, int height, std::uint64_t seed,
                           const SceneDatasetOptions& opt = {});

// A NeRF-synthetic dataset of the scene in dir: split "train" from make_scene_dataset(views = train_views)
// and split "test" from an orbit at 30 degrees elevation (like the Blender test split) starting at a
// seed-drawn azimuth: a turntable for evaluation whose views are not train views.
void write_scene_dataset(const std::string& dir, const ProceduralScene& scene, int train_views, int test_views,
                         int width, int height, std::uint64_t seed, const SceneDatasetOptions& opt = {});

}  // namespace mneu
