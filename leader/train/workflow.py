"""Train on a dataset folder: frames -> preprocessing (cached) -> targets -> training loop."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from leader.config import to_dict
from leader.data.augment import AugmentConfig
from leader.data.learning import prepare_samples, preprocess_config_for, scene_center
from leader.data.sequence import split_frames
from leader.data.specs import DatasetSpec
from leader.io import atomic_write_text
from leader.model import make_config
from leader.preprocess import PreprocessConfig
from leader.train.trainer import TrainConfig, TrainResult, train


@dataclass(frozen=True)
class DataConfig:
    """Which frames of which dataset, and how they are preprocessed."""

    every: int = 1  # keep every n-th training frame
    limit: int = 0  # at most this many frames (0: all)
    center_mode: str = "public"  # see leader.data.learning.scene_center
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # moved copies of scans


def train_on_dataset(spec: DatasetSpec, root: str | Path, out_dir: str | Path,
                     config: TrainConfig, data: DataConfig = DataConfig(),
                     preprocess: PreprocessConfig | None = None, progress: bool = True
                     ) -> TrainResult:
    """Train on the training split of ``root``; writes the resolved configs into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pre = preprocess or preprocess_config_for(spec)
    frames = split_frames(spec, root, "train", data.every, data.limit or None)
    poses = np.stack([f.pose_44 for f in frames])
    center = scene_center(poses, pre.projection.max_range, data.center_mode)
    resolved = {"dataset": spec.name, "root": str(root), "frames": len(frames),
                "data": to_dict(data), "preprocess": to_dict(pre), "train": to_dict(config),
                "scene_center": [float(c) for c in center]}
    atomic_write_text(out / "run_config.json", json.dumps(resolved, indent=2))
    stride = make_config(config.preset).encoder.total_stride
    samples = prepare_samples(frames, spec, pre, center, stride, out / "cache", progress,
                              data.augment)
    return train(config, samples, pre, center, out, progress)
