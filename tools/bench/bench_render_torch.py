#!/usr/bin/python3
"""The official NeuS renderer (models/renderer.py with the official classes of models/fields.py) on the
rays `mneu bench render --save DIR` wrote, timed on the CPU, and compared with mneu's renders of them.

    mneu --threads 2 bench render --model CKPT --save DIR [--inv-s S] ...
    /usr/bin/python3 tools/bench/bench_render_torch.py --neus-dir NEUS --ckpt CKPT --dir DIR [--threads 2]

NEUS is a checkout of the official code (github.com/Totoro97/NeuS); nothing of it is part of mneu, this
script only imports it. It needs Debian's python3-torch and python3-numpy; renderer.py's two imports
used only by its mesh export (mcubes, icecream) are replaced by empty modules. The networks are built at
the sizes of confs/womask.conf (the reference architecture), filled from the checkpoint with
load_state_dict, and rendered with the womask renderer settings (64 + 64 samples, 4 up-sampling steps,
32 background samples), perturbation off and cos_anneal_ratio 1, as the official validation renders do.
DIR/meta.json gives the SDF scale and an inv_s override (--inv-s of the bench) that this script applies too.

Prints rays/s, then the PSNR of each mneu render (exact, fast) against PyTorch's, and the ratio
mneu / PyTorch of rays/s. Colours: the official networks predict B, G, R; flipped to R, G, B.
"""
import argparse
import json
import math
import pathlib
import sys
import time
import types

import numpy as np
import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from torch_env import blas_libraries  # noqa: E402


def load_official(neus_dir):
    sys.modules.setdefault("mcubes", types.ModuleType("mcubes"))
    ic = types.ModuleType("icecream")
    ic.ic = lambda *a, **k: None
    sys.modules.setdefault("icecream", ic)
    sys.path.insert(0, str(pathlib.Path(neus_dir).resolve()))
    from models.fields import NeRF, RenderingNetwork, SDFNetwork, SingleVarianceNetwork  # noqa: E402
    from models.renderer import NeuSRenderer  # noqa: E402
    return NeRF, RenderingNetwork, SDFNetwork, SingleVarianceNetwork, NeuSRenderer


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--neus-dir", required=True, help="a checkout of the official NeuS code")
    ap.add_argument("--ckpt", required=True, help="the checkpoint mneu bench render used")
    ap.add_argument("--dir", required=True, help="the directory mneu bench render --save wrote")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=512, help="rays per renderer call (the official validation uses 512)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    NeRF, RenderingNetwork, SDFNetwork, SingleVarianceNetwork, NeuSRenderer = load_official(args.neus_dir)
    out = pathlib.Path(args.dir)
    meta = json.loads((out / "meta.json").read_text())
    ckpt = torch.load(args.ckpt, map_location="cpu")
    nerf = NeRF(D=8, d_in=4, d_in_view=3, W=256, multires=10, multires_view=4, output_ch=4, skips=[4], use_viewdirs=True)
    sdf = SDFNetwork(d_out=257, d_in=3, d_hidden=256, n_layers=8, skip_in=[4], multires=6, bias=0.5,
                     scale=float(meta.get("scale", 1.0)), geometric_init=True, weight_norm=True)
    dev = SingleVarianceNetwork(init_val=0.3)
    color = RenderingNetwork(d_feature=256, mode="idr", d_in=9, d_out=3, d_hidden=256, n_layers=4, weight_norm=True,
                             multires_view=4, squeeze_out=True)
    nerf.load_state_dict(ckpt["nerf"])
    sdf.load_state_dict(ckpt["sdf_network_fine"])
    dev.load_state_dict(ckpt["variance_network_fine"])
    color.load_state_dict(ckpt["color_network_fine"])
    if meta.get("inv_s_override"):
        with torch.no_grad():
            dev.variance.fill_(math.log(meta["inv_s_override"]) / 10.0)
    renderer = NeuSRenderer(nerf, sdf, dev, color, n_samples=64, n_importance=64, n_outside=32, up_sample_steps=4,
                            perturb=0)
    rays = torch.from_numpy(np.load(out / "rays.npy")).float()
    rgb = []
    t0 = time.time()
    for b in range(0, rays.shape[0], args.batch):
        o, d = rays[b:b + args.batch, :3], rays[b:b + args.batch, 3:]
        a = torch.sum(d ** 2, dim=-1, keepdim=True)
        mid = 0.5 * (-2.0 * torch.sum(o * d, dim=-1, keepdim=True)) / a  # dataset.near_far_from_sphere
        r = renderer.render(o, d, mid - 1.0, mid + 1.0, perturb_overwrite=0, cos_anneal_ratio=1.0)
        rgb.append(torch.flip(r["color_fine"].detach(), dims=[-1]))
    seconds = time.time() - t0
    rgb = torch.cat(rgb).numpy()
    np.save(out / "torch.npy", rgb)
    n = rays.shape[0]
    print("PyTorch %s (official renderer; BLAS: %s), %d threads: %d rays in %.1f s, %.1f rays/s"
          % (torch.__version__, blas_libraries(), args.threads, n, seconds, n / seconds))
    for name in ("exact", "fast"):
        mine = np.load(out / (name + ".npy"))[:, :3]
        mse = float(np.mean((mine - rgb) ** 2))
        psnr = 10 * math.log10(1.0 / mse) if mse > 0 else float("inf")
        rps = meta[name]["rays_per_s"]
        print("mneu %-5s vs PyTorch: PSNR %.1f dB, max |diff| %.2e; rays/s %.1f = %.2fx PyTorch"
              % (name, psnr, float(np.abs(mine - rgb).max()), rps, rps / (n / seconds)))


if __name__ == "__main__":
    main()
