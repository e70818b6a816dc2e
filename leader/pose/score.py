"""Scoring many pose hypotheses against all correspondences at once."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def squared_residuals(src_n3: F64, dst_n3: F64, T_b44: F64) -> F64:
    """(B, N) squared residuals |R_b src_n + t_b - dst_n|^2 of B hypotheses in one GEMM.

    Expands |R p + t - q|^2 = |p|^2 + |q|^2 + |t|^2 + 2 (R^T t).p - 2 t.q - 2 vec(R).vec(q p^T)
    on centred coordinates (so the cancellation error stays ~1e-12 m^2), which turns the
    B x N x 3 residual tensor into a (B, 15) x (15, N) product.
    """
    src_c, dst_c = src_n3.mean(axis=0), dst_n3.mean(axis=0)
    p, q = src_n3 - src_c, dst_n3 - dst_c
    R = T_b44[:, :3, :3]
    t = np.einsum("bij,j->bi", R, src_c) + T_b44[:, :3, 3] - dst_c  # t in centred frames
    feats_n15 = np.concatenate([p, q, (q[:, :, None] * p[:, None, :]).reshape(-1, 9)], axis=1)
    coef_b15 = np.concatenate(
        [2.0 * np.einsum("bji,bj->bi", R, t), -2.0 * t, -2.0 * R.reshape(-1, 9)], axis=1
    )
    r2 = coef_b15 @ feats_n15.T
    r2 += (t * t).sum(axis=1)[:, None]
    r2 += ((p * p).sum(axis=1) + (q * q).sum(axis=1))[None, :]
    return np.maximum(r2, 0.0, out=r2)


def truncated_score(r2_bn: F64, threshold: float) -> F64:
    """(B,) truncated quadratic (MSAC) score sum_n max(0, 1 - r^2 / tau^2); higher is better."""
    s = 1.0 - r2_bn / (threshold * threshold)
    np.maximum(s, 0.0, out=s)
    return s.sum(axis=1)
