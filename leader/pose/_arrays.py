"""Conversion and validation of solver inputs (numpy arrays or torch tensors)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from leader.errors import PoseError

F64 = NDArray[np.float64]

# Relative size of the second singular value of centred points below which they count as
# collinear; the first singular value below which they count as coincident (metres, RMS).
COLLINEAR_TOL = 1e-3
COINCIDENT_TOL = 1e-6


def to_numpy(x: Any, name: str) -> np.ndarray:
    """A numpy view of ``x``; torch tensors are detached and moved to the CPU (no torch import)."""
    if hasattr(x, "detach") and hasattr(x, "cpu"):
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise PoseError(f"{name}: cannot be converted to an array ({exc})") from exc


def as_points(x: Any, name: str) -> F64:
    """``x`` as a finite float64 (N, 3) array, else PoseError naming ``name``."""
    pts = to_numpy(x, name)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise PoseError(f"{name}: expected shape (N, 3), got {pts.shape}")
    if not np.issubdtype(pts.dtype, np.number) or np.iscomplexobj(pts):
        raise PoseError(f"{name}: expected real numbers, got dtype {pts.dtype}")
    pts_n3 = np.ascontiguousarray(pts, dtype=np.float64)
    bad = ~np.isfinite(pts_n3).all(axis=1)
    if bad.any():
        raise PoseError(
            f"{name}: {int(bad.sum())} row(s) contain NaN or infinite values "
            f"(first at index {int(np.flatnonzero(bad)[0])})"
        )
    return pts_n3


def as_correspondences(local_xyz: Any, world_xyz: Any) -> tuple[F64, F64]:
    """Validated (src_n3, dst_n3): same shape, at least 3 rows, finite, not degenerate."""
    src_n3 = as_points(local_xyz, "local_xyz")
    dst_n3 = as_points(world_xyz, "world_xyz")
    if src_n3.shape != dst_n3.shape:
        raise PoseError(
            f"local_xyz and world_xyz: shapes differ, {src_n3.shape} vs {dst_n3.shape}; "
            "expected one world point per local point"
        )
    if src_n3.shape[0] < 3:
        raise PoseError(
            f"local_xyz: {src_n3.shape[0]} correspondence(s) given, at least 3 are needed"
        )
    check_spread(src_n3, "local_xyz")
    return src_n3, dst_n3


def as_reliability(u: Any, n: int) -> F64:
    """Validated finite float64 (n,) reliability vector."""
    u_n = to_numpy(u, "reliability").astype(np.float64, copy=False)
    if u_n.shape != (n,):
        raise PoseError(f"reliability: expected shape ({n},), got {u_n.shape}")
    if not np.isfinite(u_n).all():
        raise PoseError("reliability: contains NaN or infinite values")
    return u_n


def singular_spread(pts_n3: F64, weights_n: F64 | None = None) -> F64:
    """RMS extents (descending) of points about their (weighted) centroid, in metres."""
    w = np.ones(len(pts_n3)) if weights_n is None else np.asarray(weights_n, dtype=np.float64)
    w = w / w.sum()
    centred = pts_n3 - w @ pts_n3
    cov_33 = (centred * w[:, None]).T @ centred
    return np.sqrt(np.clip(np.linalg.eigvalsh(cov_33)[::-1], 0.0, None))


def check_spread(pts_n3: F64, name: str, weights_n: F64 | None = None) -> None:
    """Raise PoseError when points are (nearly) coincident or collinear: rotation undetermined."""
    s = singular_spread(pts_n3, weights_n)
    if s[0] <= COINCIDENT_TOL:
        raise PoseError(
            f"{name}: all points coincide (RMS spread {s[0]:.3g} m); a pose is undetermined"
        )
    if s[1] <= COLLINEAR_TOL * s[0]:
        raise PoseError(
            f"{name}: points are (nearly) collinear (spread ratio {s[1] / s[0]:.3g} <= "
            f"{COLLINEAR_TOL:g}); the rotation about that line is undetermined"
        )


def check_params(obj: object, positive: tuple[str, ...], counts: tuple[str, ...] = ()) -> None:
    """PoseError unless the named fields are finite and > 0 (``counts``: integers >= 1)."""
    name = type(obj).__name__
    for f in positive:
        v = getattr(obj, f)
        if not (np.isfinite(v) and v > 0):
            raise PoseError(f"{name}.{f}: expected a positive number, got {v!r}")
    for f in counts:
        v = getattr(obj, f)
        if not (isinstance(v, int | np.integer) and v >= 1):
            raise PoseError(f"{name}.{f}: expected an integer >= 1, got {v!r}")
