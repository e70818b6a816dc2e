"""Evaluate a checkpoint on a dataset split, optionally with yaw-perturbed scans."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from leader.data.sequence import Frame, split_frames
from leader.data.specs import DatasetSpec
from leader.eval.evaluate import EvalReport, evaluate
from leader.geometry.se3 import make_pose, rot_z
from leader.relocalizer import InferenceConfig, Relocalizer


@dataclass(frozen=True)
class EvalConfig:
    split: str = "test"
    every: int = 1
    limit: int = 0
    solver: str = "sc2pcr"
    yaw: str = "none"  # "none", "random" or an angle in degrees (paper supplementary Table 8)
    seed: int = 0
    phase_passes: int = 1  # InferenceConfig.phase_passes
    select_ratio: float = 0.5  # InferenceConfig.select_ratio (1.0: TRR at test off)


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
    reloc = Relocalizer.from_checkpoint(checkpoint, inference=inference)
    split = "train" if config.split == "train" else "test"
    frames = split_frames(spec, root, split, config.every, config.limit or None)
    if config.yaw == "none":
        return evaluate(reloc, spec, frames, out_dir, None, progress)
    turn = YawPerturbation(config.yaw, config.seed)
    return evaluate(reloc, spec, [turn.frame(f) for f in frames], out_dir, turn, progress)
