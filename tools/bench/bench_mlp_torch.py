#!/usr/bin/env python3
"""PyTorch peer of `mneu bench mlp`: the same NeuS SDF network, batch and thread count, timed in the
same run, with the ratio mneu / PyTorch printed per pass. Not part of CI (needs Debian's python3-torch).

    /usr/bin/python3 tools/bench/bench_mlp_torch.py --threads 2 [--batch 8192] [--reps 5] [--fastest] [--clock wall|cpu]
        [--mneu build/bin/mneu]

The network is written here from NeuS's published architecture (39 -> 256 x 8, skip at layer 4 with
division by sqrt(2), softplus beta 100, weight norm), not imported from NeuS.
"""
import argparse, json, math, os, subprocess, sys, time

# OpenBLAS sizes its own thread pool at load time, whatever torch.set_num_threads says later: give it the
# --threads count before torch is imported (unless the caller set it).
for i, arg in enumerate(sys.argv):
    if arg == "--threads" and i + 1 < len(sys.argv):
        os.environ.setdefault("OPENBLAS_NUM_THREADS", sys.argv[i + 1])
    elif arg.startswith("--threads="):
        os.environ.setdefault("OPENBLAS_NUM_THREADS", arg.split("=", 1)[1])
os.environ.setdefault("OPENBLAS_NUM_THREADS", "2")

import torch
import torch.nn as nn

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_env import blas_libraries  # noqa: E402


class SdfNet(nn.Module):
    def __init__(self, hidden=256, layers=8, multires=6, skip=(4,), d_out=257):
        super().__init__()
        self.multires, self.skip = multires, set(skip)
        enc = 3 * (1 + 2 * multires)
        dims = [enc] + [hidden] * layers + [d_out]
        self.lins = nn.ModuleList()
        for l in range(len(dims) - 1):
            out = dims[l + 1] - enc if (l + 1) in self.skip else dims[l + 1]
            self.lins.append(nn.utils.weight_norm(nn.Linear(dims[l], out)))
        self.act = nn.Softplus(beta=100)

    def embed(self, x):
        parts = [x]
        for i in range(self.multires):
            parts += [torch.sin(x * 2.0 ** i), torch.cos(x * 2.0 ** i)]
        return torch.cat(parts, -1)

    def forward(self, x):
        e = self.embed(x)
        h = e
        for l, lin in enumerate(self.lins):
            if l in self.skip:
                h = torch.cat([h, e], 1) / math.sqrt(2)
            h = lin(h)
            if l < len(self.lins) - 1:
                h = self.act(h)
        return h


def timed(fn, reps, fastest, cpu_threads):
    """Median of reps timed calls, or the fastest (the least disturbed on a shared machine). cpu_threads > 0:
    the process's CPU time divided by that many threads instead of the wall clock, as `mneu bench mlp --clock cpu`."""
    clock = (lambda: time.process_time() / cpu_threads) if cpu_threads else time.perf_counter
    fn()
    ts = []
    for _ in range(reps):
        t0 = clock(); fn(); ts.append(clock() - t0)
    ts.sort()
    return ts[0] if fastest else ts[len(ts) // 2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8192)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--mneu", default="build/bin/mneu")
    ap.add_argument("--fastest", action="store_true", help="fastest repetition instead of the median, both sides")
    ap.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                    help="cpu: process CPU time per thread, both sides (on a shared machine)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    net = SdfNet()
    x = torch.rand(a.batch, 3) * 2 - 1

    def fwd():
        with torch.no_grad():
            net(x)

    def fb():
        net.zero_grad(set_to_none=True)
        net(x)[:, :1].sum().backward()

    def eik():
        net.zero_grad(set_to_none=True)
        xr = x.clone().requires_grad_(True)
        y = net(xr)[:, :1]
        g, = torch.autograd.grad(y, xr, torch.ones_like(y), create_graph=True)
        ((g.norm(dim=1) - 1) ** 2).mean().backward()

    cpu = a.threads if a.clock == "cpu" else 0
    torch_t = {"forward (inference)": timed(fwd, a.reps, a.fastest, cpu),
               "forward+backward": timed(fb, a.reps, a.fastest, cpu),
               "eikonal (2nd order)": timed(eik, a.reps, a.fastest, cpu)}
    out = subprocess.run([a.mneu, "bench", "mlp", "--json", "--threads", str(a.threads), "--batch", str(a.batch),
                          "--reps", str(a.reps), "--clock", a.clock] + (["--fastest"] if a.fastest else []), check=True, capture_output=True, text=True).stdout
    j = json.loads(out)
    m = j["passes"]
    print(f"torch {torch.__version__} (BLAS: {blas_libraries()}, OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}), threads {a.threads}, batch {a.batch}, {'fastest' if a.fastest else 'median'} of {a.reps}, {a.clock} clock")
    print(f"mneu kernel {j['kernel_isa']}, FMA peak {j['fma_peak_gflops']:.1f} GFLOP/s (measured in mneu's run)")
    print(f"{'pass':22s} {'torch pts/s':>12s} {'mneu pts/s':>12s} {'mneu/torch':>10s} {'mneu of peak':>12s} "
          f"{'torch of peak':>13s}")
    for k, t in torch_t.items():
        tp = a.batch / t
        mp = m[k]["points_per_s"]
        tfrac = m[k]["fraction_of_peak"] * tp / mp
        print(f"{k:22s} {tp:12.0f} {mp:12.0f} {mp / tp:10.2f} {m[k]['fraction_of_peak']:12.2f} {tfrac:13.2f}")


if __name__ == "__main__":
    main()
