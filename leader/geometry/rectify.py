"""Ground rectification (paper Sec. 3.2 and supplementary eqs. rot_plane, trans_plane, rectify).

Patchwork++ labels ground points, RANSAC fits the plane ``n . p + d = 0`` to them, and the
scan is rotated so that the ground normal points along +z.

Refinement (on by default, beyond the paper): the RANSAC plane is refitted by float64 least
squares on its inliers among ALL points of the scan, repeated until the inlier set stops
changing. The fixed point no longer depends on which points Patchwork++ happened to label
(its zones and sectors are fixed in the sensor frame) nor on the RANSAC samples: on synthetic
scans a yaw of the input changes the plane by ~1e-3 deg without it and by rounding (~1e-15)
with it, so T_plane becomes yaw-equivariant like the rest of the pipeline.

Canonical frame (on by default, beyond the paper): the refit's fixed point is not unique where
the ground has steps or slopes (a curb 8 cm high, a ramp): a turned scan can start the refit
from another RANSAC plane and settle on another inlier set (measured: planes 0.03 deg and
0.9 mm apart on a generated `nclt-tiny` scan turned by 1 deg, which moved its pose by 0.17 m).
So the plane is fitted to the scan turned about z by minus its *canonical azimuth* (the
direction of the horizontal centroid, ``leader.geometry.phase``), which turns with the scan:
every turn of a scan hands Patchwork++, RANSAC and the refit the same points up to rounding,
and the plane found there is turned back. ``RectifyConfig.canonical_yaw = False`` fits in the
sensor frame, as the authors do.

RANSAC backends: "numpy" (default) draws its samples from ``np.random.default_rng(seed)`` and
is bit-reproducible; "open3d" is the authors' ``PointCloud.segment_plane`` after
``open3d.utility.random.seed(seed)``, but Open3D 0.20 runs its iterations on several threads
and returns different planes (different inlier sets) from run to run despite the seed.

Translation convention (documented choice). With the normal oriented upward (n_z > 0) the
sensor (origin) lies ``h = d / |n|`` above the plane. The paper's vector ``-d n / |n|^2`` of
eq. trans_plane is the foot point p0 of the perpendicular from the sensor onto the plane. We
rectify as ``p' = R (p - p0) + (0, 0, g) = R p + (0, 0, h + g)``, i.e. ``t_plane = (0, 0, h +
g)`` with ``g = RectifyConfig.ground_z``:

- the rectified ground is the horizontal plane z = g, the sensor sits at (0, 0, h + g);
- the sensor stays on the z axis, which is the axis of the cylindrical projection, so a yaw
  of the vehicle stays a pure shift of the azimuth;
- with g = 0 it is the authors' code ("translate by d/|n|" along z); the default g = 0.1 m
  (half a voxel) keeps the ground off a voxel boundary (see ``RectifyConfig.ground_z``).

Read literally, ``p' = R p - d n / |n|^2`` would put the ground at z = -h (1 + n_z / |n|)
(about -2 h) and move the sensor off the axis by about h sin(tilt) horizontally.

Sensor frames with z down (the points of NCLT's velodyne_sync and of the Oxford Radar
RobotCar SDK are both stored z down): ``RectifyConfig.sensor_up = "-z"`` turns the scan by pi
about x before the ground is looked for, so Patchwork++ finds the ground below the sensor and
the rectified frame is z-up whatever the sensor frame; the turn is part of ``T_plane`` (so
pose compensation undoes it), and it stays when no ground is found.

Patchwork++ keeps adaptive thresholds from scan to scan; a fresh estimator per scan makes the
result a function of the scan alone (same in training and inference, any order, any worker).
"""

from __future__ import annotations

import math
import os
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.errors import ConfigError, GeometryError
from leader.geometry.phase import canonical_azimuth
from leader.geometry.se3 import as_points, axis_angle_to_matrix, make_pose, rot_z, skew, transform

F64 = NDArray[np.float64]
E_Z = np.array([0.0, 0.0, 1.0])

#: The sensor frame's up axis -> the proper rotation that takes it onto +z (pi about x for -z).
UP_TURNS: dict[str, F64] = {"+z": np.eye(3), "-z": np.diag([1.0, -1.0, -1.0])}


@dataclass(frozen=True)
class RectifyConfig:
    """Patchwork++ parameters (every attribute of ``pypatchworkpp.Parameters``, set explicitly)
    and the RANSAC plane fit. Defaults suit a Velodyne HDL-32E mounted 1-2 m above the ground;
    set ``sensor_height`` per dataset. ``ransac_iterations``: 100 for NCLT, 1000 for Oxford
    (the authors' values).
    """

    # --- Patchwork++ (pypatchworkpp 1.4.1 Parameters; names kept identical) ---
    verbose: bool = False
    # RNR: reflected-noise removal, applied only when intensities are given
    enable_RNR: bool = True  # noqa: N815 (the pypatchworkpp name)
    enable_RVPF: bool = True  # noqa: N815
    enable_TGR: bool = True  # noqa: N815
    num_iter: int = 3
    num_lpr: int = 20
    num_min_pts: int = 10
    num_zones: int = 4
    num_rings_of_interest: int = 4
    RNR_ver_angle_thr: float = -15.0  # degrees
    RNR_intensity_thr: float = 0.2  # for intensities scaled to [0, 1]
    sensor_height: float = 1.8
    th_seeds: float = 0.125
    th_dist: float = 0.125
    th_seeds_v: float = 0.25
    th_dist_v: float = 0.1
    max_range: float = 80.0
    min_range: float = 2.7
    uprightness_thr: float = 0.707  # cos 45 deg: tolerant of tilted scans
    adaptive_seed_selection_margin: float = -1.2
    intensity_thr: float = 0.0  # unused by 1.4.1's algorithm, but uninitialised if not set
    num_sectors_each_zone: tuple[int, ...] = (16, 32, 54, 32)
    num_rings_each_zone: tuple[int, ...] = (2, 4, 4, 4)
    max_flatness_storage: int = 1000
    max_elevation_storage: int = 1000
    # Per-scan estimators never adapt these: 0 m elevation means "below the sensor", 0 flatness
    # leaves the decision to the elevation test and temporal ground revert.
    elevation_thr: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    flatness_thr: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    # --- RANSAC plane on the ground points (Open3D segment_plane semantics) ---
    ransac_backend: str = "numpy"  # or "open3d" (not reproducible, see the module docstring)
    ransac_distance: float = 0.1
    ransac_n: int = 3
    ransac_iterations: int = 100
    ransac_max_points: int = 8192  # "numpy": score hypotheses on a seeded subset (0: all points)
    seed: int = 0
    refine_least_squares: bool = True  # refit on the inliers among all points (docstring)
    refine_iterations: int = 10  # refits at most, stopping when the inlier set is unchanged
    canonical_yaw: bool = True  # fit in the scan's canonical-azimuth frame (docstring)
    # Height the rectified ground plane maps to. 0 (the authors') puts the ground exactly on a
    # voxel boundary, so its noise scatters ground points over two height layers at random
    # (about 1 % more voxels on synthetic scans, an occupancy pattern that differs from drive
    # to drive); half the 0.2 m voxel centres it in one layer. Use voxel_size / 2 in general.
    ground_z: float = 0.1
    # The sensor frame's up axis (a key of UP_TURNS): "-z" for z-down frames (module docstring).
    sensor_up: str = "+z"
    # --- plausibility / fallback ---
    min_ground_points: int = 100
    max_tilt_deg: float = 30.0
    min_sensor_height: float = 0.2
    max_sensor_height: float = 5.0

    def __post_init__(self) -> None:
        for name in ("num_sectors_each_zone", "num_rings_each_zone"):
            object.__setattr__(self, name, tuple(int(v) for v in getattr(self, name)))
        for name in ("elevation_thr", "flatness_thr"):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        _validate(self)


def _validate(c: RectifyConfig) -> None:
    checks = {
        "num_sectors_each_zone": len(c.num_sectors_each_zone) == c.num_zones,
        "num_rings_each_zone": len(c.num_rings_each_zone) == c.num_zones,
        "elevation_thr": len(c.elevation_thr) >= c.num_rings_of_interest,
        "flatness_thr": len(c.flatness_thr) >= c.num_rings_of_interest,
        "min_range/max_range": 0 <= c.min_range < c.max_range,
        "ransac_backend": c.ransac_backend in RANSAC_BACKENDS,
        "ransac_distance": c.ransac_distance > 0,
        "ransac_n": c.ransac_n >= 3,
        "ransac_iterations": c.ransac_iterations >= 1,
        "ransac_max_points": c.ransac_max_points == 0 or c.ransac_max_points >= c.ransac_n,
        "refine_iterations": c.refine_iterations >= 1,
        "min_ground_points": c.min_ground_points >= 3,
        "max_tilt_deg": 0 < c.max_tilt_deg < 90,
        "min_sensor_height/max_sensor_height": c.min_sensor_height < c.max_sensor_height,
        "sensor_height": c.sensor_height > 0,
        "ground_z": math.isfinite(c.ground_z),
        "sensor_up": c.sensor_up in UP_TURNS,
    }
    bad = [name for name, ok in checks.items() if not ok]
    if bad:
        raise ConfigError(f"RectifyConfig: invalid {', '.join(bad)} (see the field docs)")


# Every attribute of pypatchworkpp 1.4.1 ``Parameters`` (a test checks the list is complete).
PATCHWORK_FIELDS = (
    "verbose", "enable_RNR", "enable_RVPF", "enable_TGR", "num_iter", "num_lpr",
    "num_min_pts", "num_zones", "num_rings_of_interest", "RNR_ver_angle_thr",
    "RNR_intensity_thr", "sensor_height", "th_seeds", "th_dist", "th_seeds_v", "th_dist_v",
    "max_range", "min_range", "uprightness_thr", "adaptive_seed_selection_margin",
    "intensity_thr", "num_sectors_each_zone", "num_rings_each_zone", "max_flatness_storage",
    "max_elevation_storage", "elevation_thr", "flatness_thr",
)  # fmt: skip


@dataclass(frozen=True)
class PlaneFit:
    """Ground plane ``normal_3 . p + d = 0`` with a unit normal oriented upward (n_z >= 0).

    ``d`` is the height of the sensor (origin) above the plane. ``n_ground``: Patchwork++
    ground points; ``n_inliers``: points within ``ransac_distance`` of the plane (among all
    points of the scan when refined, else among the ground points); ``reason`` says why
    ``ok`` is False.
    """

    normal_3: F64
    d: float
    n_ground: int
    n_inliers: int
    ok: bool
    reason: str = ""

    @property
    def tilt_deg(self) -> float:
        return math.degrees(math.acos(min(1.0, abs(float(self.normal_3[2])))))


@dataclass(frozen=True)
class Rectification:
    """``points_rect_n3 = transform(T_plane_44, points)``; with ok=False (no ground found)
    T_plane_44 is the turn of ``RectifyConfig.sensor_up`` alone (identity for "+z")."""

    T_plane_44: F64
    points_rect_n3: F64
    ok: bool
    n_ground: int
    reason: str = ""


def minimal_rotation(n_3: ArrayLike) -> F64:
    """Eq. rot_plane: the smallest rotation taking the direction of ``n`` onto +z.

    For n_z >= 0, Rodrigues' formula exp(theta [v]x) written without the division by
    |n x e_z|: R = I + [w]x + [w]x^2 / (1 + c) with w = n_hat x e_z, c = n_hat . e_z, exact and
    smooth at n = +z (identity). For n_z < 0, where 1 + c cancels, the axis-angle form with
    theta = atan2(|w|, c). For n = -z exactly (no unique axis) it turns by pi about x.
    """
    n_hat = _unit(n_3)
    c = float(n_hat[2])
    w_3 = np.cross(n_hat, E_Z)
    if c >= 0.0:
        K = skew(w_3)
        return np.eye(3) + K + (K @ K) / (1.0 + c)
    sin = float(np.linalg.norm(w_3))
    if sin == 0.0:
        return np.diag([1.0, -1.0, -1.0])
    return axis_angle_to_matrix(w_3 / sin, math.atan2(sin, c))


def _unit(n_3: ArrayLike) -> F64:
    n = np.asarray(n_3, dtype=np.float64).reshape(-1)
    norm = float(np.linalg.norm(n)) if n.shape == (3,) else 0.0
    if not (np.all(np.isfinite(n)) and norm > 1e-12):
        raise GeometryError(f"n_3: expected a finite non-zero 3-vector, got {n_3}")
    return n / norm


def orient_upward(n_3: ArrayLike, d: float) -> tuple[F64, float]:
    """The same plane with a unit normal of n_z >= 0: (n, d) and (-n, -d) are one plane."""
    n_hat = _unit(n_3)
    d_hat = float(d) / float(np.linalg.norm(np.asarray(n_3, dtype=np.float64)))
    return (-n_hat, -d_hat) if n_hat[2] < 0 else (n_hat, d_hat)


def plane_to_transform(n_3: ArrayLike, d: float, ground_z: float = 0.0, level: bool = True
                       ) -> F64:
    """Eqs. rot_plane / trans_plane: T_plane with R n_hat = +z and t = (0, 0, d / |n| + ground_z).

    The normal is oriented upward first, so the rectified ground is z = ground_z (0 by default)
    and the sensor sits at (0, 0, d / |n| + ground_z) (see the module docstring for the
    relation to eq. trans_plane). Without ``level`` R is the identity: only the height moves.
    """
    if not (np.isfinite(d) and np.isfinite(ground_z)):
        raise GeometryError(f"d, ground_z: expected finite values, got {d}, {ground_z}")
    n_hat, h = orient_upward(n_3, d)
    R_33 = minimal_rotation(n_hat) if level else np.eye(3)
    return make_pose(R_33, (0.0, 0.0, h + float(ground_z)))


@contextmanager
def _silenced_stdout() -> Iterator[None]:
    """pypatchworkpp's constructor prints a banner via C++ std::cout: hide it (fd level)."""
    with _STDOUT_LOCK:
        try:
            sys.stdout.flush()
            saved = os.dup(1)
        except (OSError, ValueError, AttributeError):
            yield
            return
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


_STDOUT_LOCK = threading.Lock()


def patchwork_ground_indices(
    points_n3: F64, config: RectifyConfig, intensity_n: F64 | None = None
) -> NDArray[np.int64]:
    """Row indices of the points Patchwork++ labels as ground (fresh estimator per scan)."""
    import pypatchworkpp

    params = pypatchworkpp.Parameters()
    for name in PATCHWORK_FIELDS:
        value = getattr(config, name)
        setattr(params, name, list(value) if isinstance(value, tuple) else value)
    params.enable_RNR = bool(config.enable_RNR and intensity_n is not None)
    cloud = points_n3 if not params.enable_RNR else np.column_stack([points_n3, intensity_n])
    with _silenced_stdout():
        estimator = pypatchworkpp.patchworkpp(params)
    estimator.estimateGround(np.ascontiguousarray(cloud, dtype=np.float32))
    return np.sort(np.asarray(estimator.getGroundIndices(), dtype=np.int64).reshape(-1))


def ransac_plane(ground_n3: F64, config: RectifyConfig) -> tuple[F64, float, NDArray[np.int64]]:
    """RANSAC plane (seeded) with the configured backend: (n, d, inlier rows of ground_n3)."""
    return RANSAC_BACKENDS[config.ransac_backend](ground_n3, config)


def refine_plane(
    points_n3: F64, n_3: F64, d: float, distance: float, max_iterations: int
) -> tuple[F64, float, NDArray[np.int64]]:
    """Least-squares refits on {p : |n . p + d| < distance} until that set stops changing."""
    inliers_k = np.flatnonzero(np.abs(points_n3 @ n_3 + d) < distance)
    for _ in range(max_iterations):
        if len(inliers_k) < 3:
            break
        n_3, d = fit_plane_least_squares(points_n3[inliers_k])
        previous_k = inliers_k
        inliers_k = np.flatnonzero(np.abs(points_n3 @ n_3 + d) < distance)
        if np.array_equal(inliers_k, previous_k):
            break
    return n_3, d, inliers_k


def _ransac_open3d(ground_n3: F64, config: RectifyConfig) -> tuple[F64, float, NDArray[np.int64]]:
    """The authors' call: Open3D segment_plane after seeding Open3D's global generator."""
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(ground_n3))
    o3d.utility.random.seed(int(config.seed))
    plane_4, inliers = cloud.segment_plane(
        distance_threshold=float(config.ransac_distance),
        ransac_n=int(config.ransac_n),
        num_iterations=int(config.ransac_iterations),
    )
    plane_4 = np.asarray(plane_4, dtype=np.float64).reshape(4)
    return plane_4[:3], float(plane_4[3]), np.asarray(inliers, dtype=np.int64)


def _ransac_numpy(ground_n3: F64, config: RectifyConfig) -> tuple[F64, float, NDArray[np.int64]]:
    """Vectorised RANSAC with segment_plane's semantics (inlier: distance < threshold),
    every iteration run (no early stop), the first best hypothesis kept: reproducible.

    Hypotheses are drawn from and scored on at most ``ransac_max_points`` points (a seeded
    subset); the inliers of the winner are then counted on all points.
    """
    rng = np.random.default_rng(int(config.seed))
    scored_n3 = ground_n3
    if 0 < config.ransac_max_points < len(ground_n3):
        subset = np.sort(rng.choice(len(ground_n3), config.ransac_max_points, replace=False))
        scored_n3 = ground_n3[subset]
    samples = rng.integers(0, len(scored_n3), size=(config.ransac_iterations, config.ransac_n))
    pts_ib3 = scored_n3[samples]
    centroid_i3 = pts_ib3.mean(axis=1)
    _, sv_i3, Vt_i33 = np.linalg.svd(pts_ib3 - centroid_i3[:, None, :])
    # unit normal of each minimal sample; contiguous: OpenBLAS is slow on strided operands
    normals_i3 = np.ascontiguousarray(Vt_i33[:, 2, :])
    offsets_i = -np.einsum("ij,ij->i", normals_i3, centroid_i3)
    counts_i = _count_inliers(normals_i3, offsets_i, scored_n3, config.ransac_distance)
    counts_i[sv_i3[:, 1] <= 1e-9] = -1  # collinear or repeated points: no plane
    best = int(np.argmax(counts_i))
    n_3, d = normals_i3[best], float(offsets_i[best])
    inliers_k = np.flatnonzero(np.abs(ground_n3 @ n_3 + d) < config.ransac_distance)
    return n_3, d, inliers_k


def _count_inliers(
    normals_i3: F64, offsets_i: F64, pts_k3: F64, threshold: float
) -> NDArray[np.int64]:
    """Number of points with |n_i . p + d_i| < threshold for each hypothesis i."""
    counts_i = np.zeros(len(normals_i3), dtype=np.int64)
    pts_3k = np.ascontiguousarray(pts_k3.T)  # (chunk, K) products: contiguous rows
    for lo in range(0, len(normals_i3), _RANSAC_CHUNK):  # bounded memory: chunk x K distances
        chunk = slice(lo, lo + _RANSAC_CHUNK)
        dist_ik = normals_i3[chunk] @ pts_3k
        dist_ik += offsets_i[chunk, None]
        np.abs(dist_ik, out=dist_ik)
        counts_i[chunk] = np.count_nonzero(dist_ik < threshold, axis=1)
    return counts_i


_RANSAC_CHUNK = 16
RANSAC_BACKENDS: dict[str, Callable[[F64, RectifyConfig], tuple[F64, float, NDArray[np.int64]]]] = {
    "numpy": _ransac_numpy,
    "open3d": _ransac_open3d,
}


def fit_plane_least_squares(points_k3: F64) -> tuple[F64, float]:
    """Total-least-squares plane through points: normal = smallest singular vector (float64)."""
    centroid_3 = points_k3.mean(axis=0)
    _, _, Vt = np.linalg.svd(points_k3 - centroid_3, full_matrices=False)
    n_3 = Vt[2]
    return n_3, float(-n_3 @ centroid_3)


def _implausible(n_3: F64, h: float, config: RectifyConfig) -> str:
    tilt = math.degrees(math.acos(min(1.0, float(n_3[2]))))
    if tilt > config.max_tilt_deg:
        return f"ground tilt {tilt:.1f} deg > max_tilt_deg {config.max_tilt_deg}"
    if not config.min_sensor_height <= h <= config.max_sensor_height:
        return (
            f"sensor height {h:.2f} m outside [{config.min_sensor_height}, "
            f"{config.max_sensor_height}] m"
        )
    return ""


def canonical_turn(points_n3: F64) -> F64:
    """The 3x3 turn about z that takes the scan's canonical azimuth to 0 (identity when the
    horizontal centroid is at the origin): a scan turned by any yaw maps to the same points."""
    try:
        return rot_z(-canonical_azimuth(points_n3))
    except GeometryError:  # no direction to turn to (an empty or balanced scan)
        return np.eye(3)


def estimate_ground_plane(
    points_n3: ArrayLike, config: RectifyConfig, intensity_n: ArrayLike | None = None
) -> PlaneFit:
    """Patchwork++ ground points -> RANSAC plane, upward normal; ok=False when implausible.

    With ``config.canonical_yaw`` the plane is fitted in the scan's canonical-azimuth frame and
    turned back, so that it turns exactly with the scan (module docstring)."""
    pts_n3 = as_points(points_n3, "points_n3")
    inten_n = _check_intensity(intensity_n, len(pts_n3))
    if not config.canonical_yaw:
        return _fit_ground_plane(pts_n3, config, inten_n)
    R_33 = canonical_turn(pts_n3)
    plane = _fit_ground_plane(pts_n3 @ R_33.T, config, inten_n)
    return replace(plane, normal_3=R_33.T @ plane.normal_3)


def _fit_ground_plane(pts_n3: F64, config: RectifyConfig, inten_n: F64 | None) -> PlaneFit:
    """The fit of :func:`estimate_ground_plane` in the frame the points are given in."""
    if len(pts_n3) < config.min_ground_points:  # not worth (or safe) running Patchwork++ on
        ground_k = np.zeros(0, dtype=np.int64)
    else:
        ground_k = patchwork_ground_indices(pts_n3, config, inten_n)
    n_ground = len(ground_k)
    if n_ground < config.min_ground_points:
        reason = f"{n_ground} ground points < min_ground_points {config.min_ground_points}"
        return PlaneFit(E_Z.copy(), 0.0, n_ground, 0, False, reason)
    n_3, d, inliers_k = ransac_plane(pts_n3[ground_k], config)
    if config.refine_least_squares:
        n_3, d, inliers_k = refine_plane(
            pts_n3, n_3, d, config.ransac_distance, config.refine_iterations
        )
    n_3, d = orient_upward(n_3, d)
    reason = _implausible(n_3, d, config)
    if len(inliers_k) < config.min_ground_points:
        reason = f"{len(inliers_k)} plane inliers < min_ground_points {config.min_ground_points}"
    return PlaneFit(n_3, d, n_ground, len(inliers_k), not reason, reason)


def _check_intensity(intensity_n: ArrayLike | None, n: int) -> F64 | None:
    if intensity_n is None:
        return None
    inten = np.asarray(intensity_n, dtype=np.float64)
    if inten.shape != (n,) or not np.all(np.isfinite(inten)):
        raise GeometryError(f"intensity_n: expected {n} finite values, got shape {inten.shape}")
    return inten


def rectify(
    points_n3: ArrayLike, config: RectifyConfig, intensity_n: ArrayLike | None = None,
    level: bool = True,
) -> Rectification:
    """Eq. rectify: p' = R_plane p + t_plane, after the turn of ``config.sensor_up`` onto +z;
    with ok=False (no plausible ground) T_plane is that turn alone (identity for "+z").

    Without ``level`` the scan keeps its tilt (R_plane = I) and only its height moves."""
    pts_n3 = as_points(points_n3, "points_n3")
    T_up_44, up_n3 = turn_up(pts_n3, config.sensor_up)
    plane = estimate_ground_plane(up_n3, config, intensity_n)
    if not plane.ok:
        return Rectification(T_up_44, up_n3.copy(), False, plane.n_ground, plane.reason)
    T_plane_44 = plane_to_transform(plane.normal_3, plane.d, config.ground_z, level) @ T_up_44
    return Rectification(T_plane_44, transform(T_plane_44, pts_n3), True, plane.n_ground)


def turn_up(points_n3: F64, sensor_up: str) -> tuple[F64, F64]:
    """(T_up (4, 4), the points turned by it): the sensor frame turned so that up is +z."""
    if sensor_up not in UP_TURNS:
        raise ConfigError(f"sensor_up: expected one of {sorted(UP_TURNS)}, got {sensor_up!r}")
    if sensor_up == "+z":  # no arithmetic: the z-up path stays bit for bit what it was
        return np.eye(4), points_n3
    R_33 = UP_TURNS[sensor_up]
    return make_pose(R_33, np.zeros(3)), points_n3 @ R_33.T


class Rectifier(Protocol):
    """Anything that rectifies a scan: ``rectifier(points_n3, intensity_n) -> Rectification``."""

    def __call__(
        self, points_n3: ArrayLike, intensity_n: ArrayLike | None = None
    ) -> Rectification: ...


@dataclass(frozen=True)
class PatchworkRectifier:
    """Patchwork++ + RANSAC ground rectification (the paper's)."""

    config: RectifyConfig = field(default_factory=RectifyConfig)

    def __call__(self, points_n3: ArrayLike, intensity_n: ArrayLike | None = None) -> Rectification:
        return rectify(points_n3, self.config, intensity_n)


@dataclass(frozen=True)
class HeightRectifier:
    """The ground plane of :class:`PatchworkRectifier`, but only its height is corrected.

    T_plane = (0, 0, h + ground_z), no levelling rotation: a tilted scan reaches the network
    tilted, with its ground where training put it. Paper Table 5 tests the tolerance to pitch
    and roll "without relying on ground point correction"; without the height as well (the
    "none" rectifier) every height feature would move by the sensor height too.
    """

    config: RectifyConfig = field(default_factory=RectifyConfig)

    def __call__(self, points_n3: ArrayLike, intensity_n: ArrayLike | None = None) -> Rectification:
        return rectify(points_n3, self.config, intensity_n, level=False)


@dataclass(frozen=True)
class IdentityRectifier:
    """No rectification: T_plane = I, ok=True (to disable the step, e.g. in ablations)."""

    config: RectifyConfig = field(default_factory=RectifyConfig)

    def __call__(self, points_n3: ArrayLike, intensity_n: ArrayLike | None = None) -> Rectification:
        pts_n3 = as_points(points_n3, "points_n3")
        return Rectification(np.eye(4), pts_n3.copy(), True, 0)


RECTIFIERS: dict[str, Callable[[RectifyConfig], Rectifier]] = {
    "patchwork": PatchworkRectifier,
    "height": HeightRectifier,
    "none": IdentityRectifier,
}


def make_rectifier(name: str, config: RectifyConfig | None = None) -> Rectifier:
    """Rectifier registered under ``name`` ("patchwork", "height" or "none")."""
    if name not in RECTIFIERS:
        raise ConfigError(f"rectifier: expected one of {sorted(RECTIFIERS)}, got {name!r}")
    return RECTIFIERS[name](config if config is not None else RectifyConfig())
