"""Final pose refinement: iteratively re-weighted least squares with a shrinking threshold.

The public LEADER / SC2-PCR inference stops at the best seed hypothesis (a fit to 20 points);
this refinement re-fits on all inliers of that hypothesis (residual below the solver's inlier
threshold) with Tukey biweights, re-computing them every iteration, and lets the threshold
follow the measured noise: tau <- clip(noise_sigmas * sigma_hat, min_threshold, inlier_threshold).
Starting at the solver's inlier threshold, tau shrinks while the pose improves and converges
jointly with it. The fixed point (T*, tau*) depends on the data only, not on the starting
hypothesis (within its basin), which makes the solvers permutation-robust and lets RANSAC and
SC2-PCR agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from leader.errors import PoseError
from leader.pose._arrays import check_params, check_spread
from leader.pose.kabsch import kabsch_fit

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class RefineParams:
    """Parameters of :func:`refine_pose`.

    enabled: run the refinement (False reproduces the public code: best hypothesis as is).
    noise_sigmas: final threshold in units of the estimated per-axis noise sigma (Tukey's c).
    min_threshold: floor of the threshold in metres (noise-free data would drive it to 0).
    max_iterations: IRLS iterations at most.
    tol: convergence tolerance on the pose change, relative to the point spread.
    """

    enabled: bool = True
    noise_sigmas: float = 4.0
    min_threshold: float = 1e-3
    max_iterations: int = 100
    tol: float = 1e-9

    def __post_init__(self) -> None:
        check_params(self, ("noise_sigmas", "min_threshold", "tol"), ("max_iterations",))


def tukey_weights(r_n: F64, c: float) -> F64:
    """Tukey biweight (1 - (r/c)^2)^2 for r < c, else 0: continuous, so inliers fade out."""
    x = 1.0 - (r_n / c) ** 2
    np.maximum(x, 0.0, out=x)
    return x * x


@lru_cache(maxsize=16)
def _consistency(k: float) -> float:
    """kappa(k): Tukey-weighted RMS / sigma for isotropic 3-D Gaussian residuals cut at k sigma.

    Dividing the weighted RMS by kappa makes sigma_hat consistent at the fixed point tau = k sigma.
    """
    r = np.linspace(0.0, k, 20001)
    dens = r * r * np.exp(-0.5 * r * r)  # Maxwell density up to a constant
    w = (1.0 - (r / k) ** 2) ** 2  # both ends of the integrands vanish: plain sums integrate
    return float(np.sqrt((w * r * r * dens).sum() / (3.0 * (w * dens).sum())))


def residual_norms(src_n3: F64, dst_n3: F64, T_44: F64) -> F64:
    """|R src + t - dst| per correspondence."""
    d = src_n3 @ T_44[:3, :3].T
    d += T_44[:3, 3] - dst_n3
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def _next_threshold(r_n: F64, w_n: F64, threshold: float, p: RefineParams) -> float:
    """tau = clip(k * sigma_hat, min_threshold, threshold) from the Tukey-weighted RMS residual."""
    wsum = w_n.sum()
    sigma = np.sqrt((w_n @ (r_n * r_n)) / (3.0 * wsum)) / _consistency(p.noise_sigmas)
    return float(np.clip(p.noise_sigmas * sigma, p.min_threshold, threshold))


def refine_pose(
    src_n3: F64, dst_n3: F64, T0_44: F64, threshold: float, params: RefineParams | None = None
) -> tuple[F64, F64]:
    """IRLS refinement of ``T0_44``; returns (T_44, final inlier weights_n, zero = outlier).

    Each iteration: residuals under T, Tukey weights at the current threshold, a new noise
    estimate (hence threshold) and a weighted Kabsch fit. Stops when pose and threshold are
    stable, or when fewer than 3 correspondences keep a weight (the caller then rejects).
    """
    p = params or RefineParams()
    r = residual_norms(src_n3, dst_n3, T0_44)
    candidates = r < threshold  # the inliers of the starting hypothesis
    w_n = np.zeros(len(r))
    if not p.enabled or np.count_nonzero(candidates) < 3:
        w_n[candidates] = 1.0
        return T0_44, w_n
    T_44, w_n[candidates] = _irls(src_n3[candidates], dst_n3[candidates], T0_44, threshold, p)
    return T_44, w_n


def _irls(src_n3: F64, dst_n3: F64, T_44: F64, threshold: float, p: RefineParams):
    """Joint fixed point of the Tukey-weighted Kabsch fit and the noise-driven threshold."""
    scale = max(float(np.sqrt(((src_n3 - src_n3.mean(0)) ** 2).sum(1).mean())), 1e-9)
    tau = threshold
    r = residual_norms(src_n3, dst_n3, T_44)
    w = tukey_weights(r, tau)
    for _ in range(p.max_iterations):
        if np.count_nonzero(w) < 3:
            break
        tau_next = _next_threshold(r, w, threshold, p)
        T_next = kabsch_fit(src_n3, dst_n3, w)
        step = max(np.abs(T_next[:3, :3] - T_44[:3, :3]).max(),
                   np.abs(T_next[:3, 3] - T_44[:3, 3]).max() / scale)
        converged = step < p.tol and abs(tau_next - tau) <= p.tol * tau
        T_44, tau = T_next, tau_next
        r = residual_norms(src_n3, dst_n3, T_44)
        w = tukey_weights(r, tau)
        if converged:
            break
    return T_44, w


def refine_and_check(
    src_n3: F64, dst_n3: F64, T0_44: F64, threshold: float, params: RefineParams | None = None
) -> F64:
    """:func:`refine_pose`, then PoseError unless >= 3 non-collinear inliers support the pose."""
    T_44, w_n = refine_pose(src_n3, dst_n3, T0_44, threshold, params)
    inliers = w_n > 0
    if inliers.sum() < 3:
        raise PoseError(
            f"only {int(inliers.sum())} correspondence(s) agree with the best pose within "
            f"{threshold} m; at least 3 are needed"
        )
    check_spread(src_n3[inliers], "inlier local_xyz", w_n[inliers])
    check_spread(dst_n3[inliers], "inlier world_xyz", w_n[inliers])
    return T_44
