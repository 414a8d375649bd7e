#pragma once
// core/torch_checkpoint.hpp: reads the tensors of a torch.save checkpoint (the zip format that
// PyTorch writes by default since 1.6), such as NeuS's ckpt_NNNNNN.pth, without PyTorch.
//
// The archive: <stem>/data.pkl (pickle protocol 2), <stem>/data/<key> (raw little-endian storages),
// <stem>/version; the top folder may have any name. A tensor in data.pkl is
// torch._utils._rebuild_tensor_v2(persistent_id ('storage', torch.FloatStorage, key, location, numel),
// storage_offset, size, stride, requires_grad, backward_hooks): a strided view of a storage.
// The whole pickle is parsed (the optimizer state too) but only the tensors that are direct values of
// a top-level dict are collected; any location ('cpu', 'cuda:0') is accepted.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace mneu {

struct TorchTensor {
  std::vector<std::int64_t> shape;  // {} for a 0-dim tensor such as variance_network_fine.variance
  std::vector<float> data;          // row-major, contiguous, float32 (float64 storages are rounded)
};

struct TorchCheckpoint {
  // Every tensor of every top-level state dict, keyed "<top key>.<name>":
  // "sdf_network_fine.lin0.weight_v", "nerf.pts_linears.0.weight", "variance_network_fine.variance".
  std::map<std::string, TorchTensor> tensors;
  std::int64_t iter_step = -1;        // the top-level 'iter_step' int, -1 if absent
  std::vector<std::string> top_keys;  // the top-level dict's keys, in file order
};

// Throws Error (file, place, what) for: not a zip, a compressed entry, no <folder>/data.pkl, a bad
// or disallowed pickle, a missing or short storage, a view outside its storage, a tensor of a
// non-float dtype in a state dict, a top level that is not a dict.
TorchCheckpoint read_torch_checkpoint(const std::string& path);
// The same, from the bytes of a .pth file; `name` locates errors.
TorchCheckpoint parse_torch_checkpoint(std::string bytes, const std::string& name);

}  // namespace mneu
