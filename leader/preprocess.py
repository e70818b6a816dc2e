"""Scan preprocessing shared by training and inference (paper Sec. 3.2, Spatial Transformation).

``preprocess_scan``: range filter -> ground rectification -> (optional) ground cut ->
cylindrical projection (eq. geo_proj; or none, ``projection.grid = "cartesian"``, Table 3
"w/o ST") -> voxelization -> yaw-invariant features f_i = [y^v, z^v, I^v]. Training targets
and inference both start from its output, so the two cannot drift apart.

Frames: ``points_m3`` are the kept points in the RECTIFIED sensor frame, p' = T_plane p.
A pose estimated from them maps rectified points to the world; eq. pose_comp turns it back
into a sensor pose: ``T_final = T* @ inv(T_plane)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.config import ProjectionConfig
from leader.errors import ConfigError, GeometryError
from leader.geometry.cylindrical import range_filter
from leader.geometry.grids import get_grid
from leader.geometry.phase import align_phase
from leader.geometry.rectify import RECTIFIERS, Rectification, RectifyConfig, make_rectifier
from leader.geometry.se3 import invert, make_pose, rot_z
from leader.geometry.voxelize import REDUCE_MODES, VoxelGrid, voxelize

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class PreprocessConfig:
    """Everything that turns a raw scan into network input; saved next to every checkpoint."""

    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    rectify: RectifyConfig = field(default_factory=RectifyConfig)
    rectifier: str = "patchwork"  # or "none"
    reduce: str = "nearest"  # or "mean"
    intensity_scale: float = 1.0 / 255.0  # NCLT stores uint8 intensities
    # Turn each rectified scan so its canonical azimuth lies on a multiple of ``phase_bins``
    # azimuth bins (leader.geometry.phase): with phase_bins a multiple of the encoder stride,
    # the whole pipeline is exactly yaw-equivariant for every angle, not only on the grid.
    phase_align: bool = True
    phase_bins: int = 16
    # Drop the points at most this many metres above the fitted ground before projection
    # (None keeps every point, as the paper does). See :func:`drop_ground` for why.
    ground_clearance: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.projection, dict):  # from_dict(to_dict(config)) round trip
            object.__setattr__(self, "projection", ProjectionConfig(**self.projection))
        if isinstance(self.rectify, dict):
            object.__setattr__(self, "rectify", RectifyConfig(**self.rectify))
        if self.rectifier not in RECTIFIERS:
            raise ConfigError(f"rectifier: expected one of {sorted(RECTIFIERS)}")
        if self.reduce not in REDUCE_MODES:
            raise ConfigError(f"reduce: expected one of {REDUCE_MODES}, got {self.reduce!r}")
        if not (np.isfinite(self.intensity_scale) and self.intensity_scale >= 0):
            raise ConfigError(f"intensity_scale: expected >= 0, got {self.intensity_scale}")
        if self.phase_align and self.projection.grid != "cylindrical":
            raise ConfigError("phase_align: aligns the azimuth of the cylindrical grid; set "
                              f"phase_align=False with projection.grid={self.projection.grid!r}")
        if self.ground_clearance is not None and not np.isfinite(self.ground_clearance):
            raise ConfigError(f"ground_clearance: expected a finite height in m or None, "
                              f"got {self.ground_clearance}")
        if self.ground_clearance is not None and self.rectifier == "none":
            raise ConfigError("ground_clearance: needs a rectifier that finds the ground "
                              "(patchwork or height), got rectifier='none'")
        if self.phase_bins < 1 or self.projection.azimuth_bins % self.phase_bins:
            raise ConfigError(f"phase_bins / projection.azimuth_bins: expected azimuth bins "
                              f"that are a multiple of phase_bins={self.phase_bins}, got "
                              f"{self.projection.azimuth_bins}")

    @property
    def phase_step_rad(self) -> float:
        """Angle of ``phase_bins`` azimuth bins."""
        return 2.0 * np.pi * self.phase_bins / self.projection.azimuth_bins


@dataclass(frozen=True)
class PreprocessedScan:
    """One scan as M voxels. ``coords_m3``: int64 (azimuth in [0, L_x), range, height) indices;
    ``features_m3``: float32 [r_xy, z, intensity * scale] of each voxel's point;
    ``points_m3``: float64 those points in the rectified sensor frame."""

    coords_m3: NDArray[np.int64]
    features_m3: NDArray[np.float32]
    points_m3: F64
    T_plane_44: F64
    rectified: bool
    n_input: int
    n_in_range: int
    n_ground: int


def check_scan(points_xyzi_n4: ArrayLike) -> tuple[F64, F64]:
    """(xyz (N, 3), intensity (N,)) as float64, or GeometryError naming the bad field."""
    scan = np.asarray(points_xyzi_n4, dtype=np.float64)
    if scan.ndim != 2 or scan.shape[1] != 4:
        raise GeometryError(f"points_xyzi_n4: expected shape (N, 4) x y z i, got {scan.shape}")
    bad = ~np.isfinite(scan)
    if bad.any():
        rows, cols = np.nonzero(bad)
        names = sorted({"xyzi"[c] for c in cols})
        raise GeometryError(
            f"points_xyzi_n4: {len(set(rows))} rows with NaN/inf in column(s) {names} "
            f"(first row {rows[0]})"
        )
    return scan[:, :3].copy(), scan[:, 3].copy()


def filter_range(xyz_n3: F64, projection: ProjectionConfig) -> NDArray[np.bool_]:
    """Mask of points with min_range < |p| < max_range (3D norm, strict)."""
    return range_filter(xyz_n3, projection.min_range, projection.max_range)


def rectify_scan(xyz_n3: F64, intensity_n: F64, config: PreprocessConfig) -> Rectification:
    """Ground rectification with the configured rectifier (intensities already scaled), then
    the azimuth phase alignment, folded into ``T_plane_44`` (see ``leader.geometry.phase``)."""
    rect = make_rectifier(config.rectifier, config.rectify)(xyz_n3, intensity_n)
    if not config.phase_align or rect.points_rect_n3.shape[0] == 0:
        return rect
    points_n3, turn_44 = align_phase(rect.points_rect_n3, config.phase_step_rad)
    return replace(rect, points_rect_n3=points_n3, T_plane_44=turn_44 @ rect.T_plane_44)


def drop_ground(rect: Rectification, intensity_n: F64, config: PreprocessConfig
                ) -> tuple[Rectification, F64]:
    """Keep the points more than ``config.ground_clearance`` above the rectified ground plane
    ``z = RectifyConfig.ground_z`` (a departure from the paper, off by default).

    The ground is most of a scan's voxels but says little about where the sensor is on a road,
    and its rings are centred on the sensor: a training copy of a scan from a moved sensor
    (leader.data.augment) has rings off centre by exactly its move, a shortcut to the target
    that no real scan from that place has. The cut is a height in the rectified frame, so it
    commutes with every yaw and keeps the pipeline exactly equivariant. A scan whose ground
    was not found keeps every point: its frame says nothing about where the ground is.
    """
    if config.ground_clearance is None or not rect.ok:
        return rect, intensity_n
    keep_n = rect.points_rect_n3[:, 2] > config.rectify.ground_z + config.ground_clearance
    return replace(rect, points_rect_n3=rect.points_rect_n3[keep_n]), intensity_n[keep_n]


def voxelize_scan(
    proj_n3: F64, intensity_n: F64, rect_n3: F64, config: PreprocessConfig
) -> VoxelGrid:
    """Voxelize projected points; intensity and Cartesian points break exact ties."""
    p = config.projection
    tiebreak_n4 = np.column_stack([intensity_n, rect_n3])
    return voxelize(proj_n3, p.voxel_size, get_grid(p).period(p), config.reduce, tiebreak_n4)


def scan_features(grid: VoxelGrid, intensity_n: F64,
                  projection: ProjectionConfig | None = None) -> NDArray[np.float32]:
    """f_i = [y^v, z^v, I^v]: horizontal range, height, intensity (all yaw-invariant).

    The Cartesian grid (``projection.grid``) gets the same three features of its voxels.
    """
    p = projection or ProjectionConfig()
    rz_m2 = get_grid(p).radial_height(grid.values_m3, p)
    intensity_m = grid.gather(intensity_n)
    return np.column_stack([rz_m2[:, 0], rz_m2[:, 1], intensity_m]).astype(np.float32)


def preprocess_scan(points_xyzi_n4: ArrayLike, config: PreprocessConfig) -> PreprocessedScan:
    """Raw scan (N, 4) -> voxels, features and rectified points (see module docstring)."""
    return preprocess_turns(points_xyzi_n4, config, (0.0,))[0]


def preprocess_turns(points_xyzi_n4: ArrayLike, config: PreprocessConfig,
                     turns_rad: Sequence[float]) -> list[PreprocessedScan]:
    """:func:`preprocess_scan` of the rectified scan turned about z by each angle.

    Rectification (and phase alignment) runs once; each turn re-projects and re-voxelizes, and
    its ``T_plane_44`` includes the turn. Test-time phase passes use sub-grid turns.
    """
    xyz_n3, intensity_n = check_scan(points_xyzi_n4)
    keep = filter_range(xyz_n3, config.projection)
    xyz_n3, intensity_n = xyz_n3[keep], intensity_n[keep] * config.intensity_scale
    rect = rectify_scan(xyz_n3, intensity_n, config)
    rect, intensity_n = drop_ground(rect, intensity_n, config)
    scans = []
    for angle in turns_rad:
        points_n3, T_plane_44 = rect.points_rect_n3, rect.T_plane_44
        if angle:
            R_33 = rot_z(float(angle))
            points_n3 = points_n3 @ np.ascontiguousarray(R_33.T)
            T_plane_44 = make_pose(R_33, np.zeros(3)) @ T_plane_44
        grid_kind = get_grid(config.projection)
        grid = voxelize_scan(grid_kind.project(points_n3, config.projection), intensity_n,
                             points_n3, config)
        scans.append(PreprocessedScan(
            coords_m3=grid.coords_m3,
            features_m3=scan_features(grid, intensity_n, config.projection),
            points_m3=np.asarray(grid.gather(points_n3), dtype=np.float64),
            T_plane_44=T_plane_44,
            rectified=rect.ok,
            n_input=int(keep.shape[0]),
            n_in_range=int(keep.sum()),
            n_ground=rect.n_ground,
        ))
    return scans


def _check_pose(T_44: ArrayLike, name: str) -> F64:
    T = np.asarray(T_44, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise GeometryError(f"{name}: expected a finite 4x4 pose, got shape {T.shape}")
    return T


def scene_coordinate_targets(
    local_points_m3: ArrayLike, T_gt_44: ArrayLike, T_plane_44: ArrayLike, center_3: ArrayLike
) -> F64:
    """Targets c_w = R' c_l + t' - center with [R'|t'] = T_gt @ inv(T_plane), float64.

    ``local_points_m3`` are rectified points (``PreprocessedScan.points_m3``); inv(T_plane)
    returns them to the sensor frame and T_gt (sensor -> world) to the world. The centre is
    subtracted from t' before adding the points, so UTM-sized offsets cancel first.
    """
    pts = np.asarray(local_points_m3, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise GeometryError(f"local_points_m3: expected finite (M, 3), got shape {pts.shape}")
    center = np.asarray(center_3, dtype=np.float64).reshape(-1)
    if center.shape != (3,) or not np.all(np.isfinite(center)):
        raise GeometryError(f"center_3: expected a finite 3-vector, got {center_3}")
    T = _check_pose(T_gt_44, "T_gt_44") @ invert(_check_pose(T_plane_44, "T_plane_44"))
    # A contiguous R^T: multi-threaded OpenBLAS takes ~100x longer on the transposed view.
    return pts @ np.ascontiguousarray(T[:3, :3].T) + (T[:3, 3] - center)
