"""SC2-PCR: second-order spatial compatibility (Chen et al., CVPR 2022), plus IRLS refinement.

Written from the algorithm of the paper with the parameters of the LEADER public inference:
1. length consistency d_ij = | |p_i - p_j| - |q_i - q_j| |; first-order compatibility
   clamp(1 - d^2 / d_thre^2, 0); hard compatibility d < d_thre;
2. seeds: leading eigenvector of the first-order matrix (power iteration) as confidence,
   non-maximum suppression within nms_radius in the local frame, the top seed_ratio * N;
3. second order SC2 = hard * (hard @ hard) on the seed rows (exact 0/1 counts, float32 GEMM);
4. per seed: its k1 most SC2-compatible correspondences, the k2 best of them by the local SC2
   with the seed, weights from the leading eigenvector of their local SC2 matrix, weighted SVD;
5. the hypothesis with the best truncated residual score on all correspondences wins;
6. (added here) IRLS refinement with a shrinking threshold, see :mod:`leader.pose.refine`.

Ties are broken by rigid-invariant keys (first-order compatibility, then coordinates), never by
input position, so a permutation of the correspondences gives the same pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from leader.errors import PoseError
from leader.pose._arrays import check_params
from leader.pose.kabsch import kabsch_batch
from leader.pose.refine import RefineParams, refine_and_check
from leader.pose.score import squared_residuals, truncated_score
from leader.pose.select import top_k_by_reliability

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class SC2PCRParams:
    """Parameters of :func:`solve_sc2pcr`; defaults are those of the LEADER public inference.

    inlier_threshold: residual (m) of the truncated hypothesis score and the refinement's start
        (3.0 m in the public code, 2.0 m in a later fork).
    d_thre: length-consistency threshold (m) of the compatibility measures.
    power_iterations: power-iteration steps for every leading eigenvector.
    seed_ratio: fraction of the correspondences kept as seeds after NMS.
    nms_radius: non-maximum-suppression radius (m) in the local frame.
    max_correspondences: cap on N (the most reliable first when a reliability vector is given,
        else the first ones); memory grows as 8 N^2 bytes.
    k1, k2: sizes of the first and second consensus sets around each seed.
    block_rows: rows per block when building the N x N matrices (cache-sized work).
    refine: the final IRLS refinement (enabled=False reproduces the public code).
    """

    inlier_threshold: float = 3.0
    d_thre: float = 2.0
    power_iterations: int = 10
    seed_ratio: float = 0.15
    nms_radius: float = 0.1
    max_correspondences: int = 3000
    k1: int = 30
    k2: int = 20
    block_rows: int = 128
    refine: RefineParams = field(default_factory=RefineParams)

    def __post_init__(self) -> None:
        check_params(self, ("inlier_threshold", "d_thre", "seed_ratio", "nms_radius"),
                     ("power_iterations", "max_correspondences", "k1", "k2", "block_rows"))
        if self.k2 > self.k1:
            raise PoseError(f"SC2PCRParams.k2: expected <= k1 = {self.k1}, got {self.k2}")


def compatibility_matrices(src_n3: F64, dst_n3: F64, d_thre: float, block_rows: int = 128):
    """(first-order SC_nn float32, hard 0/1 H_nn int8), built block by block in cache.

    Distances are computed per pair from centred float32 coordinates (exact per pair, so a
    permutation permutes the matrices bit for bit; ~1e-5 m error at 100 m spread).
    """
    P = (src_n3 - src_n3.mean(0)).astype(np.float32).T.copy()
    Q = (dst_n3 - dst_n3.mean(0)).astype(np.float32).T.copy()
    n = P.shape[1]
    sc_nn, hard_nn = np.empty((n, n), np.float32), np.empty((n, n), np.int8)
    dp, dq, tmp = (np.empty((block_rows, n), np.float32) for _ in range(3))
    for s in range(0, n, block_rows):
        e = min(n, s + block_rows)
        m = e - s
        for X, buf in ((P, dp[:m]), (Q, dq[:m])):
            _block_distances(X, s, e, buf, tmp[:m])
        d = dp[:m]
        np.subtract(d, dq[:m], out=d)
        np.abs(d, out=d)
        np.less(d, d_thre, out=hard_nn[s:e], casting="unsafe")
        np.square(d, out=d)
        d *= -1.0 / (d_thre * d_thre)
        d += 1.0
        np.maximum(d, 0.0, out=sc_nn[s:e])
    return sc_nn, hard_nn


def _block_distances(X_3n: F32, s: int, e: int, out: F32, tmp: F32) -> None:
    """Euclidean distances from points s..e to all points, coordinate by coordinate, into out."""
    np.subtract.outer(X_3n[0, s:e], X_3n[0], out=out)
    np.square(out, out=out)
    for c in (1, 2):
        np.subtract.outer(X_3n[c, s:e], X_3n[c], out=tmp)
        np.square(tmp, out=tmp)
        out += tmp
    np.sqrt(out, out=out)


def leading_eigenvector(M: np.ndarray, iterations: int) -> np.ndarray:
    """Power iteration from the all-ones vector; works on (n, n) or batched (b, n, n)."""
    v = np.ones(M.shape[:-1], dtype=M.dtype)
    for _ in range(iterations):
        v = np.einsum("...ij,...j->...i", M, v) if M.ndim == 3 else M @ v
        v /= np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)
    return v.astype(np.float64)


def pick_seeds(src_n3: F64, dst_n3: F64, conf_n: F64, radius: float, count: int) -> I64:
    """Top-``count`` local maxima of the confidence within ``radius`` (local frame), best first.

    Exact confidence ties are ordered by the coordinates, so the order is permutation-invariant.
    """
    from scipy.spatial import cKDTree  # imported here: scipy.spatial costs ~0.4 s to load

    suppressed = np.zeros(len(conf_n), dtype=bool)
    pairs = cKDTree(src_n3).query_pairs(radius, output_type="ndarray")
    if len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        suppressed[i[conf_n[j] > conf_n[i]]] = True
        suppressed[j[conf_n[i] > conf_n[j]]] = True
    order = np.lexsort((*dst_n3.T[::-1], *src_n3.T[::-1], -conf_n))
    return order[~suppressed[order]][:count].astype(np.int64)


def _top_sorted(score_bn: F64, k: int) -> I64:
    """Per row, the indices of the k largest scores in descending order."""
    part = np.argpartition(-score_bn, k - 1, axis=1)[:, :k]
    vals = np.take_along_axis(score_bn, part, axis=1)
    return np.take_along_axis(part, np.argsort(-vals, axis=1, kind="stable"), axis=1)


def count_matmul(a_i8: np.ndarray, b_i8: np.ndarray) -> np.ndarray:
    """Exact product of 0/1 int8 matrices as a float32 BLAS GEMM (counts exact for N < 2^24).

    Not torch's int8 GEMM (``torch._int_mm``): on a CPU without VNNI (torch 2.13, 2-core AMD
    EPYC) it ran 43-49x slower than float32, 4.3 s against 88 ms at 450 x 3000 x 3000
    (``benchmarks/bench_solvers.py``).
    """
    return a_i8.astype(np.float32) @ b_i8.astype(np.float32)


def consensus_sets(sc_nn: F32, hard_nn: np.ndarray, seeds_s: I64, k1: int) -> I64:
    """(S, k1) for each seed: itself, then its most SC2-compatible correspondences.

    Score SC2 + 0.5 SC1: SC2 counts are integers, the first-order term only breaks their ties.
    """
    seed_hard = np.ascontiguousarray(hard_nn[seeds_s])
    sc2 = count_matmul(seed_hard, hard_nn) * seed_hard  # SC2 = H * (H @ H) on the seed rows
    score = sc2 + 0.5 * sc_nn[seeds_s].astype(np.float64)
    score[np.arange(len(seeds_s)), seeds_s] = np.inf
    return _top_sorted(score, k1)


def second_order(hard_bkk: np.ndarray) -> np.ndarray:
    """SC2 = H * (H @ H) for a batch of 0/1 matrices."""
    return hard_bkk * (hard_bkk @ hard_bkk)


def seed_hypotheses(
    src_n3: F64, dst_n3: F64, sc_nn: F32, hard_nn: np.ndarray, knn_sk: I64, p: SC2PCRParams, k2: int
) -> F64:
    """(S, 4, 4): per seed, a weighted SVD on its k2 best, weights from the local eigenvector.

    The local matrices are gathered from the global ones (same float32 distances throughout).
    """
    hard = hard_nn[knn_sk[:, :, None], knn_sk[:, None, :]].astype(np.float64)
    sc2_seed_row = (hard[:, :1] @ hard)[:, 0] * hard[:, 0]  # local SC2 with the seed
    score = sc2_seed_row + 0.5 * sc_nn[knn_sk[:, :1], knn_sk]
    score[:, 0] = np.inf  # the seed itself stays first
    idx_sk2 = np.take_along_axis(knn_sk, _top_sorted(score, k2), axis=1)
    m2 = second_order(hard_nn[idx_sk2[:, :, None], idx_sk2[:, None, :]].astype(np.float64))
    m2[:, np.arange(k2), np.arange(k2)] = 0.0
    w = leading_eigenvector(m2, p.power_iterations)
    return kabsch_batch(src_n3[idx_sk2], dst_n3[idx_sk2], w)


def cap_correspondences(n: int, reliability_n: F64 | None, cap: int) -> I64 | None:
    """Indices of the kept correspondences when n exceeds the cap (most reliable first)."""
    if n <= cap:
        return None
    if reliability_n is None:
        return np.arange(cap, dtype=np.int64)
    return top_k_by_reliability(reliability_n, cap)


def best_hypothesis(src_n3: F64, dst_n3: F64, p: SC2PCRParams) -> F64:
    """The SC2-PCR hypothesis with the best truncated residual score (no refinement)."""
    n = len(src_n3)
    k1 = min(p.k1, n)
    k2 = min(p.k2, k1)
    sc_nn, hard_nn = compatibility_matrices(src_n3, dst_n3, p.d_thre, p.block_rows)
    conf = leading_eigenvector(sc_nn, p.power_iterations)
    seeds = pick_seeds(src_n3, dst_n3, conf, p.nms_radius, max(1, int(p.seed_ratio * n)))
    knn = consensus_sets(sc_nn, hard_nn, seeds, k1)
    T_s44 = seed_hypotheses(src_n3, dst_n3, sc_nn, hard_nn, knn, p, k2)
    scores = truncated_score(squared_residuals(src_n3, dst_n3, T_s44), p.inlier_threshold)
    return T_s44[int(np.argmax(scores))]


def solve_sc2pcr(
    src_n3: F64, dst_n3: F64, reliability_n: F64 | None = None, params: SC2PCRParams | None = None
) -> F64:
    """Pose T_44 with dst ~ T src by SC2-PCR then IRLS refinement (paper eq. ransac, [Chen22]).

    Deterministic; the refinement runs on the (capped) correspondences the hypotheses saw.
    """
    p = params or SC2PCRParams()
    keep = cap_correspondences(len(src_n3), reliability_n, p.max_correspondences)
    if keep is not None:
        src_n3, dst_n3 = src_n3[keep], dst_n3[keep]
    T0_44 = best_hypothesis(src_n3, dst_n3, p)
    return refine_and_check(src_n3, dst_n3, T0_44, p.inlier_threshold, p.refine)
