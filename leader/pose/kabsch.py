"""Weighted rigid (rotation + translation, no scale) least-squares fit: Kabsch / Umeyama."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from leader.errors import PoseError
from leader.pose._arrays import as_points, to_numpy

F64 = NDArray[np.float64]


def _rotations_from_cross_cov(H_b33: F64) -> F64:
    """R = V diag(1, 1, det(V U^T)) U^T for each H = U S V^T (the reflection fix)."""
    U, _, Vt = np.linalg.svd(H_b33)
    V = np.swapaxes(Vt, -1, -2)
    Ut = np.swapaxes(U, -1, -2)
    d = np.sign(np.linalg.det(V @ Ut))  # +-1: V and U are orthogonal
    V[..., :, 2] *= d[..., None]
    return V @ Ut


def kabsch_batch(src_bk3: F64, dst_bk3: F64, weights_bk: F64 | None = None) -> F64:
    """Batched weighted Kabsch: (B, 4, 4) poses with dst ~ R src + t for each batch entry.

    Weights are normalised per entry; an all-zero weight row falls back to uniform weights so
    that a degenerate hypothesis yields some pose rather than NaNs (scoring rejects it).
    """
    src = np.asarray(src_bk3, dtype=np.float64)
    dst = np.asarray(dst_bk3, dtype=np.float64)
    B, K = src.shape[:2]
    w = np.ones((B, K)) if weights_bk is None else np.asarray(weights_bk, dtype=np.float64)
    total = w.sum(axis=1, keepdims=True)
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 1.0 / K)
    src_c = np.einsum("bk,bki->bi", w, src)
    dst_c = np.einsum("bk,bki->bi", w, dst)
    H = np.einsum("bk,bki,bkj->bij", w, src - src_c[:, None], dst - dst_c[:, None])
    R = _rotations_from_cross_cov(H)
    T = np.zeros((B, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = dst_c - np.einsum("bij,bj->bi", R, src_c)
    T[:, 3, 3] = 1.0
    return T


def kabsch_fit(src_n3: F64, dst_n3: F64, weights_n: F64 | None = None) -> F64:
    """Unchecked single fit on validated float64 arrays (the inner loop of the refinement)."""
    if weights_n is None:
        w = np.full(len(src_n3), 1.0 / len(src_n3))
    else:
        w = weights_n / weights_n.sum()
    src_c = w @ src_n3
    dst_c = w @ dst_n3
    H = ((src_n3 - src_c) * w[:, None]).T @ (dst_n3 - dst_c)
    R = _rotations_from_cross_cov(H[None])[0]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = dst_c - R @ src_c
    return T


def kabsch(src_n3: Any, dst_n3: Any, weights_n: Any = None) -> F64:
    """Rigid transform T_44 minimising sum_i w_i |R src_i + t - dst_i|^2 (float64).

    Kabsch's SVD solution with the determinant fix (never a reflection); Umeyama without scale.
    Weights must be non-negative with a positive sum.
    """
    src = as_points(src_n3, "src_n3")
    dst = as_points(dst_n3, "dst_n3")
    if src.shape != dst.shape or len(src) == 0:
        raise PoseError(f"kabsch: src {src.shape} and dst {dst.shape} must be equal, non-empty")
    w = None
    if weights_n is not None:
        w = to_numpy(weights_n, "weights_n").astype(np.float64)
        if w.shape != (len(src),) or not np.isfinite(w).all() or (w < 0).any():
            raise PoseError(f"weights_n: expected {len(src)} finite non-negative weights")
        if w.sum() <= 0:
            raise PoseError("weights_n: the weights sum to zero")
    return kabsch_fit(src, dst, w)
