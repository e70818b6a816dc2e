"""The voxel grids a scan can be encoded on: a registry keyed by ``ProjectionConfig.grid``.

- "cylindrical" (the paper's Spatial Transformation, eq. geo_proj / inv_proj): axis 0 is the
  scaled azimuth, cyclic with period L_x; a yaw turn is a shift along it.
- "cartesian" (Table 3 "w/o ST"): the rectified (x, y, z) voxelized with the same delta. The
  horizontal axes are moved by a whole number of voxels, ``ceil(max_range / delta)``, so every
  index is non-negative, and the "period" handed to the voxelizer exceeds the index span, so
  nothing wraps; no axis is cyclic and a yaw turn re-grids the scan.

Each grid maps points to grid coordinates, voxel values to the yaw-invariant features
(horizontal range, height) and voxel centres back to points in the rectified sensor frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.config import GRID_KINDS, ProjectionConfig
from leader.geometry.cylindrical import project, unproject
from leader.geometry.se3 import as_points
from leader.geometry.voxelize import voxel_centres

F64 = NDArray[np.float64]


def cartesian_offset_m(projection: ProjectionConfig) -> float:
    """The shift of x and y: a whole number of voxels covering the maximum range."""
    return math.ceil(projection.max_range / projection.voxel_size) * projection.voxel_size


def _cartesian_project(points_n3: F64, projection: ProjectionConfig) -> F64:
    out_n3 = as_points(points_n3, "points_n3").copy()
    out_n3[:, :2] += cartesian_offset_m(projection)
    return out_n3


def _cartesian_recover(grid_n3: F64, projection: ProjectionConfig) -> F64:
    out_n3 = np.array(grid_n3, dtype=np.float64)
    out_n3[:, :2] -= cartesian_offset_m(projection)
    return out_n3


def _cartesian_period(projection: ProjectionConfig) -> int:
    # Indices lie in [0, 2 * offset / delta): one more bin than that never wraps.
    return 2 * math.ceil(projection.max_range / projection.voxel_size) + 1


def _cartesian_radial_height(values_m3: F64, projection: ProjectionConfig) -> F64:
    xyz_m3 = _cartesian_recover(values_m3, projection)
    return np.column_stack([np.hypot(xyz_m3[:, 0], xyz_m3[:, 1]), xyz_m3[:, 2]])


@dataclass(frozen=True)
class Grid:
    """One voxel grid: how points enter it and how voxels leave it."""

    name: str
    cyclic: bool  # axis 0 wraps with period ``period(projection)``
    project: Callable[[F64, ProjectionConfig], F64]
    recover: Callable[[F64, ProjectionConfig], F64]  # grid coordinates -> rectified points
    period: Callable[[ProjectionConfig], int]  # the voxelizer's wrap of axis 0
    radial_height: Callable[[F64, ProjectionConfig], F64]  # voxel values -> (r_xy, z)


GRIDS: dict[str, Grid] = {
    "cylindrical": Grid(
        "cylindrical", True,
        project=lambda pts, p: project(pts, p.scale),
        recover=lambda q, p: unproject(q, p.scale),
        period=lambda p: p.azimuth_bins,
        radial_height=lambda v, p: v[:, 1:3],  # the projection's own (r_xy, z)
    ),
    "cartesian": Grid("cartesian", False, _cartesian_project, _cartesian_recover,
                      _cartesian_period, _cartesian_radial_height),
}
assert tuple(GRIDS) == GRID_KINDS


def get_grid(projection: ProjectionConfig) -> Grid:
    return GRIDS[projection.grid]  # ProjectionConfig validated the name


def voxel_points(coords_k3: ArrayLike, stride: int, projection: ProjectionConfig) -> F64:
    """Rectified points of voxel centres at ``stride`` (eq. inv_proj on the cylindrical grid)."""
    centres_k3 = voxel_centres(coords_k3, projection.voxel_size, stride)
    return get_grid(projection).recover(centres_k3, projection)
