"""Inference facade: one LiDAR scan in, a 6-DoF world pose out.

``Relocalizer.predict`` reads as the paper's pipeline:
scan -> rectify -> project -> voxelize (``preprocess_scan``) -> encode -> regress (the network)
-> recover (eq. inv_proj) -> select (eq. selection) -> solve (eq. ransac) -> compensate
(eq. pose_comp).
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from leader.checkpoint import load_checkpoint
from leader.config import ProjectionConfig
from leader.device import synchronize
from leader.errors import ConfigError
from leader.geometry.grids import voxel_points
from leader.geometry.se3 import rot_z
from leader.loss import get_loss
from leader.model.network import LeaderNet, NetworkOutput
from leader.pose import (
    RELIABLE_RATIO,
    RansacParams,
    SC2PCRParams,
    compensate_pose,
    select_reliable,
    solve_pose,
)
from leader.preprocess import PreprocessConfig, PreprocessedScan, preprocess_turns
from leader.runtime import tune_cpu_allocator

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class InferenceConfig:
    """Selection and solver settings (eq. selection, eq. ransac)."""

    solver: str = "sc2pcr"
    solver_params: SC2PCRParams | RansacParams | None = None
    select_ratio: float = RELIABLE_RATIO
    min_points: int = 50
    # Test-time phase passes: encode the scan turned by j / K of the alignment grid step
    # (j = 0..K-1) and solve once on the pooled correspondences (K times the network cost).
    phase_passes: int = 1

    def __post_init__(self) -> None:
        if self.phase_passes < 1:
            raise ConfigError(f"phase_passes: expected >= 1, got {self.phase_passes}")


@dataclass
class Prediction:
    """Result of one scan. ``voxel_coords`` are encoder-output voxel indices (azimuth first),
    ``scene_coords`` the predicted world coordinates of those voxels, ``selected`` the indices
    the solver used, ``pose`` the sensor-to-world pose T_final (float64)."""

    pose: F64
    pose_rectified: F64
    T_plane: F64
    rectified: bool
    voxel_coords: NDArray[np.int64]
    local_points: F64
    scene_coords: F64
    reliability: NDArray[np.float32]
    selected: NDArray[np.int64]
    timings_ms: dict[str, float] = field(default_factory=dict)


class _Timer:
    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        yield
        self.ms[name] = (time.perf_counter() - t0) * 1e3


def recover_local_points(coords_m3: ArrayLike, stride: int, projection: ProjectionConfig) -> F64:
    """Eq. inv_proj on encoder-output voxel centres q = (C + stride/2) * delta."""
    return voxel_points(coords_m3, stride, projection)


def regress(model: LeaderNet, scan: PreprocessedScan) -> NetworkOutput:
    """Encode and regress one preprocessed scan (no gradient)."""
    x = model.make_input([torch.from_numpy(scan.coords_m3)],
                         [torch.from_numpy(scan.features_m3)])
    with torch.inference_mode():
        return model(x)


def _pooled(parts: list[np.ndarray]) -> np.ndarray:
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


class Relocalizer:
    """A trained LeaderNet plus the preprocessing and solver it is used with."""

    def __init__(self, model: LeaderNet, scene_center: ArrayLike = (0.0, 0.0, 0.0),
                 preprocess: PreprocessConfig | None = None,
                 inference: InferenceConfig | None = None, loss: str = "trr") -> None:
        tune_cpu_allocator()
        # The training loss says how the fourth output reads as reliability (matching: -u).
        self.reliability = get_loss(loss).reliability
        self.model = model.eval()
        self.scene_center = np.asarray(scene_center, dtype=np.float64).reshape(3)
        self.preprocess = preprocess or PreprocessConfig(projection=model.config.projection)
        self.inference = inference or InferenceConfig()
        if self.preprocess.projection != model.config.projection:
            raise ValueError("preprocess.projection must equal the model's projection config")

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike[str], device: torch.device | str = "cpu",
                        inference: InferenceConfig | None = None, **preprocess_overrides: Any
                        ) -> Relocalizer:
        """Load a checkpoint; keyword arguments replace fields of its PreprocessConfig."""
        from dataclasses import replace

        ckpt = load_checkpoint(path)
        preprocess = replace(ckpt.preprocess, **preprocess_overrides)
        loss = ckpt.extra.get("train", {}).get("loss", "trr")
        return cls(ckpt.build_model(device), ckpt.scene_center, preprocess, inference, loss)

    def predict(self, points_xyzi: ArrayLike) -> Prediction:
        """Relocalize one scan of (N, 4) points x, y, z, intensity in the sensor frame."""
        timer = _Timer()
        passes = self.inference.phase_passes
        turns = [j * self.preprocess.phase_step_rad / passes for j in range(passes)]
        with timer("preprocess"):  # range filter -> rectify (+ align) -> project -> voxelize
            scans = preprocess_turns(points_xyzi, self.preprocess, turns)
        with timer("network"):  # encode -> regress
            outs = [regress(self.model, s) for s in scans]
            synchronize(self.model.device)  # CUDA runs asynchronously: time the work here
        with timer("select"):  # eq. inv_proj (in the frame of pass 0), then eq. selection
            coords_m3, local_m3, world_m3, u_m = self._correspondences(outs, turns)
            selected = select_reliable(u_m, self.inference.select_ratio,
                                       self.inference.min_points)
        scan = scans[0]
        with timer("solve"):  # eq. ransac, then eq. pose_comp
            T_star = self._solve(local_m3[selected], world_m3[selected], u_m[selected])
            pose = compensate_pose(T_star, scan.T_plane_44)
        timer.ms["total"] = sum(timer.ms.values())
        return Prediction(pose, T_star, scan.T_plane_44, scan.rectified, coords_m3, local_m3,
                          world_m3, u_m, selected, timer.ms)

    def _solve(self, local_k3: F64, world_k3: F64, u_k: NDArray[np.float32]) -> F64:
        return solve_pose(local_k3, world_k3, self.inference.solver, reliability=u_k,
                          params=self.inference.solver_params)

    def solve_subset(self, pred: Prediction, indices: ArrayLike) -> F64:
        """The sensor pose solved from the correspondences ``indices`` of ``pred`` alone
        (e.g. one reliability quartile, supplementary Table S3); raises PoseError."""
        idx = np.asarray(indices, dtype=np.int64)
        T_star = self._solve(pred.local_points[idx], pred.scene_coords[idx],
                             pred.reliability[idx])
        return compensate_pose(T_star, pred.T_plane)

    def _correspondences(self, outs: list[NetworkOutput], turns: list[float]
                         ) -> tuple[NDArray[np.int64], F64, F64, NDArray[np.float32]]:
        """Voxel coordinates, local points (frame of pass 0), world points and u of all passes."""
        coords, local, world, u = [], [], [], []
        for out, angle in zip(outs, turns, strict=True):
            c_m3 = out.coords_m4[:, 1:].cpu().numpy()
            p_m3 = recover_local_points(c_m3, out.stride, self.preprocess.projection)
            if angle:  # undo the pass's turn: back into the frame of pass 0
                p_m3 = p_m3 @ np.ascontiguousarray(rot_z(-angle).T)
            coords.append(c_m3)
            local.append(p_m3)
            world.append(out.xyz_m3.double().cpu().numpy() + self.scene_center)
            u.append(self.reliability(out.u_m).float().cpu().numpy())
        return _pooled(coords), _pooled(local), _pooled(world), _pooled(u)
