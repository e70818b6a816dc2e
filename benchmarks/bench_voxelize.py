"""Vectorised voxelize against a per-point Python loop, side by side in one run.

    python benchmarks/bench_voxelize.py [--points 120000] [--loop-points 20000]

The loop (a dict from voxel key to the nearest point so far) is timed on a subset and scaled
linearly to the full count; the printed number is the ratio of the two. This replaces a
wall-clock bound in the test suite, which loaded CI cores made flaky.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from leader.config import ProjectionConfig
from leader.geometry.cylindrical import project
from leader.geometry.voxelize import voxelize


def python_loop_voxelize(proj_n3: np.ndarray, delta: float, bins: int) -> dict:
    """Per point: voxel key, keep the point closest to the voxel centre (reference speed)."""
    best: dict[tuple[int, int, int], tuple[float, int]] = {}
    for i, p in enumerate(proj_n3.tolist()):
        key = (int(p[0] // delta) % bins, int(p[1] // delta), int(p[2] // delta))
        d = sum((v / delta - np.floor(v / delta) - 0.5) ** 2 for v in p)
        if key not in best or d < best[key][0]:
            best[key] = (d, i)
    return best


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=120_000)
    parser.add_argument("--loop-points", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cfg = ProjectionConfig()
    cart = np.random.default_rng(0).normal(size=(args.points, 3)) * [30.0, 30.0, 2.0]
    proj = project(cart, cfg.scale)
    vec_s = best_of(lambda: voxelize(proj, cfg.voxel_size, cfg.azimuth_bins, "nearest"),
                    args.repeats)
    sub = proj[: args.loop_points]
    loop_s = best_of(lambda: python_loop_voxelize(sub, cfg.voxel_size, cfg.azimuth_bins), 1)
    loop_s *= args.points / len(sub)
    print(f"{args.points} points: vectorised {vec_s * 1e3:.1f} ms, Python loop (scaled) "
          f"{loop_s * 1e3:.0f} ms, ratio {loop_s / vec_s:.0f}x")


if __name__ == "__main__":
    main()
