"""Benchmark of the pose solvers: SC2-PCR (with and without the added refinement) and RANSAC.

Problems: ~420 correspondences (the top 50% of an NCLT-like scan's ~835 encoder voxels, eq.
selection) and 3000 (SC2-PCR's cap), 50% outliers, 5 cm Gaussian noise, LiDAR-like geometry.
Prints the median time over repeats and the mean / max translation and rotation errors over
the scenes, then a per-stage breakdown of SC2-PCR. For reference, the authors' SC2-PCR took
12 ms (420) and 650 ms (3000) on a 2-core CPU and ended 0.04-0.11 m / 1.5-2.5 deg off on real
predictions (not comparable with these synthetic errors; timings are from another machine).

    python benchmarks/bench_solvers.py [--scenes 5] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from leader.geometry.se3 import pose_error
from leader.pose import RansacParams, RefineParams, SC2PCRParams, select_reliable, solve_pose
from leader.pose import sc2pcr as sc2
from leader.pose.refine import refine_and_check
from leader.pose.score import squared_residuals, truncated_score
from leader.pose.synthetic import make_correspondences

AUTHORS_MS = {420: 12.0, 3000: 650.0}
SOLVERS: dict[str, Callable] = {
    "sc2pcr": lambda c: solve_pose(c.local_n3, c.world_n3, "sc2pcr"),
    "sc2pcr-public": lambda c: solve_pose(
        c.local_n3, c.world_n3, "sc2pcr", params=SC2PCRParams(refine=RefineParams(False))
    ),
    "ransac": lambda c: solve_pose(c.local_n3, c.world_n3, "ransac", params=RansacParams()),
}


def scan_problem(rng: np.random.Generator, n: int):
    """n correspondences; for 420, the eq.-selection half of an 835-voxel scan."""
    if n != 420:
        return make_correspondences(rng, n, 0.5, noise=0.05)
    c = make_correspondences(rng, 840, 0.5, noise=0.05)
    keep = select_reliable(rng.random(840))  # uninformative reliability: 50% outliers remain
    return type(c)(c.local_n3[keep], c.world_n3[keep], c.T_gt_44, c.inlier_n[keep])


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def stage_breakdown(c, repeats: int) -> dict[str, float]:
    """Median milliseconds of each SC2-PCR stage on one problem."""
    p, src, dst = SC2PCRParams(), c.local_n3, c.world_n3
    n = len(src)
    out: dict[str, float] = {}
    sc, hard = sc2.compatibility_matrices(src, dst, p.d_thre, p.block_rows)
    conf = sc2.leading_eigenvector(sc, p.power_iterations)
    seeds = sc2.pick_seeds(src, dst, conf, p.nms_radius, int(p.seed_ratio * n))
    knn = sc2.consensus_sets(sc, hard, seeds, p.k1)
    T_s = sc2.seed_hypotheses(src, dst, sc, hard, knn, p, p.k2)
    T0 = T_s[int(np.argmax(truncated_score(squared_residuals(src, dst, T_s), 3.0)))]
    stages = {
        "compatibility": lambda: sc2.compatibility_matrices(src, dst, p.d_thre, p.block_rows),
        "eigenvector": lambda: sc2.leading_eigenvector(sc, p.power_iterations),
        "seeds+nms": lambda: sc2.pick_seeds(src, dst, conf, p.nms_radius, int(0.15 * n)),
        "sc2+knn": lambda: sc2.consensus_sets(sc, hard, seeds, p.k1),
        "hypotheses": lambda: sc2.seed_hypotheses(src, dst, sc, hard, knn, p, p.k2),
        "scoring": lambda: truncated_score(squared_residuals(src, dst, T_s), 3.0),
        "refinement": lambda: refine_and_check(src, dst, T0, 3.0),
    }
    for name, fn in stages.items():
        out[name] = median_ms(fn, repeats)
    return out


def count_product_rows(repeats: int) -> list[str]:
    """SC2's seed-row count product as the float32 GEMM we use against torch's int8 GEMM
    (``torch._int_mm``, our engine before 2026-12-25), side by side on the same 0/1 matrices."""
    import torch

    rng, rows = np.random.default_rng(0), []
    for seeds, n in ((63, 420), (270, 1800), (450, 3000)):
        hard_nn = (rng.random((n, n)) < 0.3).astype(np.int8)
        seed_sn = np.ascontiguousarray(hard_nn[:seeds])
        f32 = median_ms(lambda a=seed_sn, b=hard_nn: sc2.count_matmul(a, b), repeats)
        i8 = median_ms(lambda a=seed_sn, b=hard_nn: torch._int_mm(
            torch.from_numpy(a), torch.from_numpy(b)), repeats)
        rows.append(f"{seeds:>4} x {n:>4} x {n:>4}  float32 {f32:8.2f} ms  int8 {i8:8.2f} ms"
                    f"  int8 / float32 {i8 / f32:6.1f}")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"{'N':>5} {'solver':<14} {'median ms':>10} {'x authors':>9} "
          f"{'mean m':>8} {'max m':>8} {'mean deg':>9} {'max deg':>8}")
    for n in (420, 3000):
        problems = [scan_problem(rng, n) for _ in range(args.scenes)]
        for name, solve in SOLVERS.items():
            times = [median_ms(lambda c=c, f=solve: f(c), args.repeats) for c in problems]
            errs = np.array([pose_error(solve(c), c.T_gt_44) for c in problems])
            t = float(np.median(times))
            print(f"{len(problems[0].local_n3):>5} {name:<14} {t:>10.2f} "
                  f"{t / AUTHORS_MS[n]:>9.2f} {errs[:, 0].mean():>8.4f} {errs[:, 0].max():>8.4f} "
                  f"{errs[:, 1].mean():>9.4f} {errs[:, 1].max():>8.4f}")
    print("\nSC2-PCR stages (ms, first problem of each size):")
    for n in (420, 3000):
        stages = stage_breakdown(scan_problem(np.random.default_rng(args.seed), n), args.repeats)
        print(f"{n:>5} " + "  ".join(f"{k} {v:.2f}" for k, v in stages.items()))
    print("\nSC2 count product (seed rows x N x N), both engines on the same matrices:")
    print("\n".join(count_product_rows(args.repeats)))
    print("\n'x authors' = median time / the authors' SC2-PCR time (12 ms at 420, 650 ms at 3000"
          " on their 2-core CPU: another machine, indicative only).")


if __name__ == "__main__":
    main()
