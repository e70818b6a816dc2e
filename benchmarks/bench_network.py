"""The LEADER network on one NCLT-like synthetic scan: parameter count, eval forward, and a
training step (forward + backward + Adam), medians over repeats.

    python benchmarks/bench_network.py [--preset full] [--repeats 5] [--device cpu]

Reference (authors' MinkowskiEngine model on such a scan, 2-core CPU): 73.06 M parameters,
876 ms forward, 2.6 s per training step (batch 1); the paper counts 69.67 M parameters and
48 ms per frame on an RTX 3090.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scan_inputs import city_scans, voxelized

from leader.loss import trr_loss
from leader.model import LeaderNet, make_config

REFERENCE = {"params_m": 73.06, "paper_params_m": 69.67, "forward_ms": 876.0, "step_ms": 2600.0}


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _median_ms(fn, repeats: int, device: str) -> float:
    fn()
    _sync(device)
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        out.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="full")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    coords, feats = voxelized(city_scans(1)[0])
    c, f = torch.from_numpy(coords), torch.from_numpy(feats)
    torch.manual_seed(0)
    net = LeaderNet(make_config(args.preset)).to(args.device)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)

    def forward():
        with torch.inference_mode():
            return net(net.make_input([c], [f]))

    def train_step():
        out = net(net.make_input([c], [f]))
        loss = trr_loss(out.xyz_m3, torch.zeros_like(out.xyz_m3), out.u_m, out.batch_index)
        opt.zero_grad()
        loss.mean().backward()
        opt.step()

    net.eval()
    n_out = forward().xyz_m3.shape[0]
    fwd = _median_ms(forward, args.repeats, args.device)
    net.train()
    step = _median_ms(train_step, args.repeats, args.device)
    params = net.num_parameters() / 1e6
    name = torch.cuda.get_device_name() if args.device.startswith("cuda") else "cpu"
    print(f"preset {args.preset} on {name} ({torch.get_num_threads()} threads): "
          f"{len(coords)} input voxels -> {n_out} at stride 16")
    ratio = params / REFERENCE["paper_params_m"]
    print(f"parameters      {params:8.2f} M   (authors' ME model {REFERENCE['params_m']} M, "
          f"paper {REFERENCE['paper_params_m']} M: ratio {ratio:.3f})")
    print(f"eval forward    {fwd:8.1f} ms  (ME on 2-core CPU {REFERENCE['forward_ms']:.0f} ms: "
          f"ratio {fwd / REFERENCE['forward_ms']:.2f})")
    print(f"train step      {step:8.1f} ms  (ME on 2-core CPU {REFERENCE['step_ms']:.0f} ms: "
          f"ratio {step / REFERENCE['step_ms']:.2f})")


if __name__ == "__main__":
    main()
