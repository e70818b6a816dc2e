"""Classic 3-point RANSAC with MSAC scoring, adaptive stopping and IRLS refinement."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from leader.errors import PoseError
from leader.pose._arrays import check_params
from leader.pose.kabsch import kabsch_batch
from leader.pose.refine import RefineParams, refine_and_check
from leader.pose.score import squared_residuals, truncated_score

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class RansacParams:
    """Parameters of :func:`solve_ransac`.

    inlier_threshold: residual (m) under which a correspondence supports a hypothesis; also the
        starting threshold of the refinement. 3.0 m like the public SC2-PCR setting.
    max_iterations: hypotheses drawn at most.
    confidence: probability of drawing one all-inlier sample, for the adaptive stopping count
        log(1 - confidence) / log(1 - w^3), w the best inlier ratio so far.
    batch_size: hypotheses drawn and scored together (vectorised); stopping is checked per batch.
    min_triangle_ratio: samples whose triangle has 2 * area / longest_side^2 below this, in the
        local or the world frame, are near-collinear and rejected (equilateral: 0.866).
    min_side: samples whose longest side is below this (m) are coincident and rejected.
    seed: seed of the np.random.Generator that draws the samples (they depend on seed and N only).
    refine: the final IRLS refinement.
    """

    inlier_threshold: float = 3.0
    max_iterations: int = 10_000
    confidence: float = 0.999
    batch_size: int = 256
    min_triangle_ratio: float = 0.01
    min_side: float = 1e-3
    seed: int = 0
    refine: RefineParams = field(default_factory=RefineParams)

    def __post_init__(self) -> None:
        check_params(self, ("inlier_threshold", "min_triangle_ratio", "min_side"),
                     ("max_iterations", "batch_size"))
        if not 0.0 < self.confidence < 1.0:
            raise PoseError(f"RansacParams.confidence: expected (0, 1), got {self.confidence}")


def draw_triplets(rng: np.random.Generator, n: int, count: int) -> I64:
    """(count, 3) index triplets, distinct within each row, uniform over ordered triplets."""
    i = rng.integers(0, n, count)
    j = rng.integers(0, n - 1, count)
    j += j >= i
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    k = rng.integers(0, n - 2, count)
    k += k >= lo  # skip the two taken indices, in increasing order, to stay uniform
    k += k >= hi
    return np.stack([i, j, k], axis=1).astype(np.int64)


def well_shaped(tri_b33: F64, min_ratio: float, min_side: float) -> NDArray[np.bool_]:
    """True for triangles that are neither near-collinear nor coincident (rigid-invariant)."""
    e1 = tri_b33[:, 1] - tri_b33[:, 0]
    e2 = tri_b33[:, 2] - tri_b33[:, 0]
    e3 = tri_b33[:, 2] - tri_b33[:, 1]
    longest2 = np.maximum(np.maximum((e1 * e1).sum(1), (e2 * e2).sum(1)), (e3 * e3).sum(1))
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    return (longest2 > min_side * min_side) & (area2 > min_ratio * longest2)


def required_iterations(inlier_ratio: float, confidence: float) -> float:
    """Standard adaptive RANSAC count log(1 - p) / log(1 - w^3) for 3-point samples."""
    w3 = inlier_ratio**3
    if w3 >= 1.0:
        return 0.0
    if w3 <= 0.0:
        return math.inf
    return math.log(1.0 - confidence) / math.log1p(-w3)


def best_hypothesis(src_n3: F64, dst_n3: F64, p: RansacParams) -> F64:
    """The MSAC-best 3-point hypothesis, drawn batch by batch until the adaptive count is met."""
    n = len(src_n3)
    rng = np.random.default_rng(p.seed)
    best_T, best_score, best_inliers = None, -1.0, 0
    drawn, required = 0, float(p.max_iterations)
    while drawn < min(required, p.max_iterations):
        count = min(p.batch_size, p.max_iterations - drawn)
        idx_b3 = draw_triplets(rng, n, count)
        drawn += count
        src_b33, dst_b33 = src_n3[idx_b3], dst_n3[idx_b3]
        ok = well_shaped(src_b33, p.min_triangle_ratio, p.min_side)
        ok &= well_shaped(dst_b33, p.min_triangle_ratio, p.min_side)
        if not ok.any():
            continue
        T_b44 = kabsch_batch(src_b33[ok], dst_b33[ok])
        r2_bn = squared_residuals(src_n3, dst_n3, T_b44)
        scores = truncated_score(r2_bn, p.inlier_threshold)
        b = int(np.argmax(scores))
        if scores[b] > best_score:
            best_T, best_score = T_b44[b], float(scores[b])
            best_inliers = int(np.count_nonzero(r2_bn[b] < p.inlier_threshold**2))
            required = required_iterations(best_inliers / n, p.confidence)
    if best_T is None:
        raise PoseError(f"ransac: all {drawn} samples were degenerate (collinear or coincident)")
    return best_T


def solve_ransac(
    src_n3: F64, dst_n3: F64, reliability_n: F64 | None = None, params: RansacParams | None = None
) -> F64:
    """Pose T_44 with dst ~ T src by 3-point RANSAC then IRLS refinement (paper eq. ransac).

    ``reliability_n`` is accepted for interface symmetry and not used. Deterministic given
    ``params.seed``; rigid-equivariant since samples depend on the seed and N only.
    """
    p = params or RansacParams()
    T0_44 = best_hypothesis(src_n3, dst_n3, p)
    return refine_and_check(src_n3, dst_n3, T0_44, p.inlier_threshold, p.refine)
