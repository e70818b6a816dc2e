"""Sparse engine, old against new, side by side in one run: forward and training step of the
`tiny` (batch 4) and `full` (batch 1) networks on HDL-32E scans of the procedural city.

    python benchmarks/bench_engine.py [--baseline-ref 717e968] [--rounds 2] [--repeats 5]

The baseline is the project at ``--baseline-ref`` (default: the last commit with the
gather-matmul-scatter engine), checked out with ``git worktree`` into a temporary folder.
Each engine runs in its own subprocess, alternated ``--rounds`` times, so both see the same
machine state; medians over ``--repeats`` per round, then the median over rounds.

The new engine is timed twice: with per-scan neighbour maps kept (``reuse``: every epoch
after the first, what the trainer does) and built afresh every step (``fresh``: the first
epoch, or a loader that changes the voxels every step).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = (("tiny", 4), ("full", 1))

WORKER = r'''
import json, statistics, sys, time
sys.path.insert(0, sys.argv[1]); sys.path.insert(1, sys.argv[2])
import torch
from scan_inputs import city_scans, voxelized
from leader.loss import trr_loss
from leader.model import LeaderNet, make_config
try:
    from leader.runtime import tune_cpu_allocator
    tune_cpu_allocator()
except ImportError:  # the baseline has no allocator tuning
    pass
mode, repeats = sys.argv[3], int(sys.argv[4])
scans = [voxelized(s) for s in city_scans(4, "tiny", seed=3)]
coords = [torch.from_numpy(c) for c, _ in scans]
feats = [torch.from_numpy(f) for _, f in scans]

def median_ms(fn):
    fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter(); fn(); out.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(out)

import leader
result = {"voxels": [int(c.shape[0]) for c in coords], "leader": leader.__file__}
for preset, batch in json.loads(sys.argv[5]):
    torch.manual_seed(0)
    net = LeaderNet(make_config(preset))
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    c, f = coords[:batch], feats[:batch]
    if mode == "reuse":
        spaces = [net.scan_space(x) for x in c]
        make = lambda: net.make_batch(spaces, f)
    else:
        make = lambda: net.make_input(c, f)

    def forward():
        with torch.inference_mode():
            return net(make())

    def step():
        out = net(make())
        loss = trr_loss(out.xyz_m3, torch.zeros_like(out.xyz_m3), out.u_m, out.batch_index)
        opt.zero_grad(); loss.mean().backward(); opt.step()

    net.eval(); fwd = median_ms(forward)
    net.train(); stp = median_ms(step)
    result[preset] = {"forward_ms": fwd, "step_ms": stp}
print(json.dumps(result))
'''


def _run(tree: Path, mode: str, repeats: int) -> dict:
    cmd = [sys.executable, "-c", WORKER, str(tree), str(tree / "benchmarks"), mode, str(repeats),
           json.dumps(CASES)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=tree)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if not Path(result["leader"]).resolve().is_relative_to(tree.resolve()):
        raise RuntimeError(f"the worker for {tree} imported leader from {result['leader']}")
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-ref", default="717e968")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old_tree = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old_tree),
                        args.baseline_ref], check=True, capture_output=True)
        try:
            runs: dict[str, list[dict]] = {"old": [], "new reuse": [], "new fresh": []}
            for _ in range(args.rounds):
                runs["old"].append(_run(old_tree, "fresh", args.repeats))
                runs["new reuse"].append(_run(ROOT, "reuse", args.repeats))
                runs["new fresh"].append(_run(ROOT, "fresh", args.repeats))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(old_tree)], check=False, capture_output=True)
    print(f"input voxels per scan: {runs['new reuse'][0]['voxels']}; baseline "
          f"{args.baseline_ref}; medians of {args.rounds} rounds x {args.repeats} repeats")
    print("| network | measure | old ms | new (maps reused) ms | x faster | new (fresh maps) ms "
          "| x faster |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for preset, batch in CASES:
        for key, label in (("forward_ms", "eval forward"), ("step_ms", "training step")):
            old, reuse, fresh = (statistics.median(r[preset][key] for r in runs[name])
                                 for name in ("old", "new reuse", "new fresh"))
            print(f"| {preset}, batch {batch} | {label} | {old:.1f} | {reuse:.1f} | "
                  f"{old / reuse:.2f} | {fresh:.1f} | {old / fresh:.2f} |")


if __name__ == "__main__":
    main()
