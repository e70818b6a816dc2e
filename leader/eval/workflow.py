"""Evaluate a checkpoint on a dataset split, optionally with yaw-perturbed scans."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from leader.data.sequence import Frame, split_frames
from leader.data.specs import DatasetSpec
from leader.device import resolve_device
from leader.errors import ConfigError
from leader.eval.evaluate import EvalReport, evaluate
from leader.geometry.se3 import make_pose, rot_z
from leader.pose import RELIABLE_RATIO, SOLVERS
from leader.relocalizer import InferenceConfig, Relocalizer

SPLITS = ("train", "test")


def parse_yaw(yaw: str) -> str:
    """``yaw`` if it is 'none', 'random' or a finite angle in degrees, else ConfigError."""
    if yaw in ("none", "random"):
        return yaw
    try:
        ok = np.isfinite(float(yaw))
    except ValueError:
        ok = False
    if not ok:
        raise ConfigError(f"yaw: expected 'none', 'random' or an angle in degrees, got {yaw!r}")
    return yaw


@dataclass(frozen=True)
class EvalConfig:
    split: str = "test"
    every: int = 1
    limit: int = 0
    solver: str = "sc2pcr"
    yaw: str = "none"  # "none", "random" or an angle in degrees (paper supplementary Table 8)
    seed: int = 0
    phase_passes: int = 1  # InferenceConfig.phase_passes
    device: str = "cpu"  # checked by leader.device.resolve_device when evaluating
    select_ratio: float = RELIABLE_RATIO  # InferenceConfig.select_ratio (1.0: TRR at test off)

    def __post_init__(self) -> None:
        """Reject what would otherwise fail every frame or evaluate another split silently."""
        checks = ((self.split in SPLITS, "split", f"one of {list(SPLITS)}", self.split),
                  (self.solver in SOLVERS, "solver", f"one of {sorted(SOLVERS)}", self.solver),
                  (self.every >= 1, "every", ">= 1", self.every),
                  (self.limit >= 0, "limit", ">= 0 (0: all frames)", self.limit),
                  (self.phase_passes >= 1, "phase_passes", ">= 1", self.phase_passes),
                  (0 < self.select_ratio <= 1, "select_ratio", "in (0, 1]", self.select_ratio))
        for ok, name, expected, got in checks:
            if not ok:
                raise ConfigError(f"eval {name}: expected {expected}, got {got!r}")
        parse_yaw(self.yaw)


@dataclass(frozen=True)
class YawPerturbation:
    """Turn each scan about z by a fixed or a per-frame random angle.

    A scan turned by Rz has the ground-truth pose T_gt Rz^-1, which :meth:`frame` returns.
    """

    yaw: str
    seed: int = 0

    def angle(self, frame: Frame) -> float:
        if self.yaw == "random":
            rng = np.random.default_rng([self.seed, frame.timestamp])
            return float(rng.uniform(-np.pi, np.pi))
        return float(np.deg2rad(float(self.yaw)))

    def __call__(self, xyzi_n4: np.ndarray, frame: Frame) -> np.ndarray:
        out = xyzi_n4.copy()
        out[:, :3] = xyzi_n4[:, :3] @ np.ascontiguousarray(rot_z(self.angle(frame)).T)
        return out

    def frame(self, f: Frame) -> Frame:
        turn_back = make_pose(rot_z(-self.angle(f)), np.zeros(3))
        return Frame(f.sequence, f.timestamp, f.pose_44 @ turn_back, f.path)


def evaluate_checkpoint(checkpoint: str | Path, spec: DatasetSpec, root: str | Path,
                        out_dir: str | Path | None, config: EvalConfig = EvalConfig(),
                        progress: bool = True) -> EvalReport:
    """Load a checkpoint and evaluate it on a split of ``root``."""
    inference = InferenceConfig(config.solver, select_ratio=config.select_ratio,
                                phase_passes=config.phase_passes)
    device = resolve_device(config.device)
    reloc = Relocalizer.from_checkpoint(checkpoint, device=device, inference=inference)
    frames = split_frames(spec, root, config.split, config.every, config.limit or None)
    if config.yaw == "none":
        return evaluate(reloc, spec, frames, out_dir, None, progress)
    turn = YawPerturbation(config.yaw, config.seed)
    return evaluate(reloc, spec, [turn.frame(f) for f in frames], out_dir, turn, progress)
