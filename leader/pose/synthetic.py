"""Synthetic LiDAR-like correspondences with outliers, for tests and benchmarks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from leader.geometry.se3 import make_pose, random_rotation, transform

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Correspondences:
    """local_n3 -> world_n3 with ground truth T_gt_44 and the inlier mask."""

    local_n3: F64
    world_n3: F64
    T_gt_44: F64
    inlier_n: NDArray[np.bool_]


def lidar_like_points(rng: np.random.Generator, n: int, max_range: float = 50.0) -> F64:
    """(n, 3) points of a scan around the origin: a ground disc and walls, denser near by.

    Ranges are log-uniform in [2, max_range] m (LiDAR density falls with range); 60% of the
    points lie on the ground (z ~ -1.8 m), the rest on vertical structures up to 8 m.
    """
    r = np.exp(rng.uniform(np.log(2.0), np.log(max_range), n))
    a = rng.uniform(-np.pi, np.pi, n)
    ground = rng.random(n) < 0.6
    z = np.where(ground, -1.8 + rng.normal(0.0, 0.05, n), rng.uniform(-1.8, 8.0, n))
    return np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)


def make_correspondences(
    rng: np.random.Generator,
    n: int,
    outlier_ratio: float = 0.5,
    noise: float = 0.05,
    translation_scale: float = 100.0,
) -> Correspondences:
    """LiDAR-like local points, their world images under a random pose plus Gaussian noise
    (per-axis std ``noise`` m), and ``round(outlier_ratio * n)`` world points replaced by
    uniform samples of the world scene's bounding box. Uniform rotation, translation uniform
    in [-translation_scale, translation_scale]^3.
    """
    local_n3 = lidar_like_points(rng, n)
    T_gt_44 = make_pose(random_rotation(rng), rng.uniform(-translation_scale, translation_scale, 3))
    world_n3 = transform(T_gt_44, local_n3) + rng.normal(0.0, noise, (n, 3))
    lo, hi = world_n3.min(axis=0), world_n3.max(axis=0)
    outliers = rng.choice(n, round(outlier_ratio * n), replace=False)
    world_n3[outliers] = rng.uniform(lo, hi, (len(outliers), 3))
    inlier_n = np.ones(n, dtype=bool)
    inlier_n[outliers] = False
    return Correspondences(local_n3, world_n3, T_gt_44, inlier_n)
