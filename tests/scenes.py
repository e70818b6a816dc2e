"""Small analytic LiDAR scans for tests that need scan-shaped input but not the synthetic city.

Rays of an HDL-32E-like sensor are intersected with a ground plane and random axis-aligned boxes
(buildings) and vertical cylinders (poles), in closed form and fully vectorised.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

HDL32_ELEVATIONS_DEG = np.linspace(-30.67, 10.67, 32)


def ray_directions(columns: int = 2170, elevations_deg=HDL32_ELEVATIONS_DEG,
                   azimuth_offset: float = 0.0) -> np.ndarray:
    """Unit rays; ``azimuth_offset`` (radians) turns every column, e.g. off the bin edges."""
    elev = np.deg2rad(np.asarray(elevations_deg))
    az = np.linspace(-np.pi, np.pi, columns, endpoint=False) + azimuth_offset
    e, a = np.meshgrid(elev, az, indexing="ij")
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)


def _box_hits(d_n3, lo_3, hi_3):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = lo_3 / d_n3, hi_3 / d_n3
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((t_far >= t_near) & (t_near > 0), t_near, np.inf)


def box_scene(seed: int, n_boxes: int = 40, extent: float = 80.0, sensor_height: float = 1.8):
    """Random boxes (lo, hi) around a sensor at the origin, ground at z = -sensor_height."""
    rng = np.random.default_rng(seed)
    boxes = []
    while len(boxes) < n_boxes:
        c = rng.uniform(-extent, extent, 2)
        if np.linalg.norm(c) < 10:
            continue
        half = rng.uniform(2, 12, 2)
        top = rng.uniform(2, 25)
        boxes.append((np.array([*(c - half), -sensor_height]), np.array([*(c + half), top])))
    return boxes


def scan(seed: int = 0, columns: int = 2170, noise: float = 0.02, max_range: float = 100.0,
         n_boxes: int = 40, sensor_height: float = 1.8, azimuth_offset: float = 0.0
         ) -> np.ndarray:
    """(N, 4) float64 points x, y, z, intensity (0..255) in the sensor frame."""
    rng = np.random.default_rng(seed)
    d_n3 = ray_directions(columns, azimuth_offset=azimuth_offset)
    t_n = np.full(len(d_n3), np.inf)
    down = d_n3[:, 2] < 0
    t_n[down] = sensor_height / -d_n3[down, 2]
    reflect = np.full(len(d_n3), 0.3)
    for lo, hi in box_scene(seed, n_boxes, sensor_height=sensor_height):
        t_box = _box_hits(d_n3, lo, hi)
        closer = t_box < t_n
        t_n = np.where(closer, t_box, t_n)
        reflect = np.where(closer, rng.uniform(0.2, 0.9), reflect)
    ok = np.isfinite(t_n) & (t_n > 1.0) & (t_n < max_range)
    r_n = t_n[ok] + rng.normal(0.0, noise, ok.sum())
    pts = d_n3[ok] * r_n[:, None]
    intensity = np.clip(reflect[ok] * 255 * rng.uniform(0.8, 1.0, ok.sum()), 0, 255).round()
    return np.concatenate([pts, intensity[:, None]], axis=1)


def voxelize_cylindrical(points_n4: np.ndarray, voxel: float = 0.2, bins: int = 1024,
                         max_radius: float | None = None):
    """Minimal cylindrical voxelization for engine tests: (coords (M,3) int64, feats (M,3))."""
    p = points_n4
    r = np.hypot(p[:, 0], p[:, 1])
    if max_radius is not None:
        p, r = p[r < max_radius], r[r < max_radius]
    s = bins * voxel / (2 * np.pi)
    a = np.floor(s * np.arctan2(p[:, 1], p[:, 0]) / voxel).astype(np.int64) % bins
    c = np.stack([a, np.floor(r / voxel).astype(np.int64),
                  np.floor(p[:, 2] / voxel).astype(np.int64)], axis=1)
    c, first = np.unique(c, axis=0, return_index=True)
    feats = np.stack([r[first], p[first, 2], p[first, 3] / 255.0], axis=1).astype(np.float32)
    return c, feats


def write_tiny_nclt(root: Path, columns: int = 120) -> tuple:
    """(spec, root): one training and one test sequence of 4 sparse scans each, in NCLT layout;
    the test drive's first two frames lie beside the training drive, the last two far off."""
    from leader.data.formats.ground_truth_h5 import write_sgloc_h5
    from leader.data.formats.nclt import write_velodyne_sync
    from leader.data.formats.splits import write_split
    from leader.data.specs import load_spec
    from leader.geometry.se3 import make_pose, rot_z
    from synth.motion.mounts import nclt_points  # velodyne_sync files are z down

    spec = load_spec("synthetic-nclt")
    for seq, xs in ((spec.train[0], (0.0, 1.0, 2.0, 3.0)), (spec.test[0], (1.2, 1.8, 9, 9))):
        stamps = np.array([1_000_000 + 200_000 * k for k in range(4)], dtype=np.int64)
        poses = np.stack([make_pose(rot_z(0.2 * k), [x, 0.0, 0.0]) for k, x in enumerate(xs)])
        for k, t in enumerate(stamps):
            pts = scan(seed=k, columns=columns, max_range=40.0)
            write_velodyne_sync(spec.scan_path(root, seq, int(t)), nclt_points(pts[:, :3]),
                                pts[:, 3].astype(np.uint8), np.zeros(len(pts), np.uint8))
        write_sgloc_h5(spec.ground_truth_path(root, seq), stamps, poses)
    write_split(spec.split_path(root, "train"), [spec.train[0]])
    write_split(spec.split_path(root, "test"), [spec.test[0]])
    return spec, root
