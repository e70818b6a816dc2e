"""Realistic benchmark inputs: HDL-32E scans in a procedural city (no files needed)."""

from __future__ import annotations

import numpy as np

from leader.preprocess import PreprocessConfig, preprocess_scan


def city_scans(count: int = 1, preset_name: str = "small", seed: int = 0,
               height: float = 1.5) -> list[np.ndarray]:
    """``count`` (N, 4) scans x, y, z, intensity from sensor poses along the longest road."""
    from synth.sensor.model import SensorModel
    from synth.sensor.raycast import make_backend
    from synth.world.city import generate_city, preset

    city = generate_city(preset(preset_name), seed)
    backend = make_backend("open3d", city.scene())
    model = SensorModel("hdl32e")
    edge = max(city.roads.edges, key=lambda e: e.length)
    line = edge.centerline_p2
    rng = np.random.default_rng(seed)
    scans = []
    for k, s in enumerate(np.linspace(0.2, 0.8, count)):
        xy = line[0] + s * (line[-1] - line[0])
        T = np.eye(4)
        yaw = 0.7 * k
        T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        T[:3, 3] = (xy[0], xy[1], float(city.terrain.mesh_height(xy[None])[0]) + height)
        scan = model.scan(backend, T, 0.0, rng)
        scans.append(np.column_stack([scan.points_n3, scan.intensity_n.astype(np.float64)]))
    return scans


def voxelized(scan_xyzi: np.ndarray, preprocess: PreprocessConfig | None = None):
    """(coords (M, 3) int64, features (M, 3) float32) of one scan, as the model gets them."""
    pre = preprocess_scan(scan_xyzi, preprocess or PreprocessConfig())
    return pre.coords_m3, pre.features_m3
