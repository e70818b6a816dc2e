"""Train on a dataset folder: frames -> preprocessing (cached) -> targets -> training loop."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from leader.config import to_dict
from leader.data.augment import AugmentConfig
from leader.data.cache import build_cache
from leader.data.learning import prepare_samples, preprocess_config_for, scene_center
from leader.data.sequence import split_frames
from leader.data.specs import DatasetSpec
from leader.data.stream import CachedSamples, FreshCopies, FreshSamples, LoaderConfig
from leader.errors import ConfigError
from leader.io import atomic_write_text
from leader.model import make_config
from leader.preprocess import PreprocessConfig
from leader.train.budget import TimeBudget
from leader.train.distributed import DistContext
from leader.train.resume import check_resume
from leader.train.trainer import (
    STATE_FILE,
    Samples,
    TrainConfig,
    TrainExtras,
    TrainResult,
    train,
)

# The configuration to run, decided from the prepared training samples (the demo sizes its
# steps by their voxels): called once, after preprocessing, on every process alike.
TrainPlan = Callable[[Samples], TrainConfig]


@dataclass(frozen=True)
class DataConfig:
    """Which frames of which dataset, and how they are preprocessed and fed."""

    every: int = 1  # keep every n-th training frame
    limit: int = 0  # at most this many frames (0: all)
    center_mode: str = "public"  # see leader.data.learning.scene_center
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # moved copies of scans
    stream: bool = False  # read the cache with DataLoader workers instead of holding it
    cache_workers: int = 1  # processes that write the preprocessing cache
    compress: bool = False  # zip-compress the cache files
    fresh_copy_prob: float = 0.0  # chance a sample is replaced by a new moved copy, per epoch
    val_split: str = ""  # split validated after every epoch ("" none, "test", ...)
    val_every: int = 10  # every n-th frame of it

    def __post_init__(self) -> None:
        if self.every < 1 or self.val_every < 1 or self.cache_workers < 1:
            raise ConfigError("every, val_every and cache_workers must be >= 1")
        if not 0 <= self.fresh_copy_prob <= 1:
            raise ConfigError(f"fresh_copy_prob: expected in [0, 1], got {self.fresh_copy_prob}")


# Fields of run_config.json a resumed run may change: how data are fed, not which.
RESUME_MAY_CHANGE = {"root", "data.stream", "data.cache_workers", "data.compress",
                     "data.val_split", "data.val_every"}


def train_on_dataset(spec: DatasetSpec, root: str | Path, out_dir: str | Path,
                     config: TrainConfig, data: DataConfig = DataConfig(),
                     preprocess: PreprocessConfig | None = None, progress: bool = True,
                     loader: LoaderConfig | None = None, force: bool = False,
                     budget: TimeBudget | None = None, plan: TrainPlan | None = None
                     ) -> TrainResult:
    """Train on the training split of ``root``; writes the resolved configs into ``out_dir``.

    With a ``budget``, training ends by its deadline (preprocessing counts against it). With a
    ``plan``, the configuration run is ``plan(samples)`` instead of ``config``.
    """
    ctx = DistContext.current()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pre = preprocess or preprocess_config_for(spec)
    frames = split_frames(spec, root, "train", data.every, data.limit or None)
    poses = np.stack([f.pose_44 for f in frames])
    center = scene_center(poses, pre.projection.max_range, data.center_mode)
    resolved = {"dataset": spec.name, "root": str(root), "frames": len(frames),
                "data": to_dict(data), "preprocess": to_dict(pre),
                "scene_center": [float(c) for c in center]}
    if (out / STATE_FILE).is_file():
        check_resume(out / "run_config.json", resolved, RESUME_MAY_CHANGE | {"train"}, force,
                     {"data": to_dict(DataConfig())})
    ctx.barrier()  # every process has read the saved file before process 0 replaces it
    stride = make_config(config.preset).encoder.total_stride
    samples = _samples(frames, spec, pre, center, stride, out, data, progress and ctx.main, ctx)
    config = config if plan is None else plan(samples)
    if ctx.main:
        atomic_write_text(out / "run_config.json",
                          json.dumps(resolved | {"train": to_dict(config)}, indent=2))
    validation = None
    if data.val_split:
        val_frames = split_frames(spec, root, data.val_split, data.val_every)
        validation = _samples(val_frames, spec, pre, center, stride, out,
                              DataConfig(stream=data.stream, cache_workers=data.cache_workers,
                                         compress=data.compress), False, ctx)
    return train(config, samples, pre, center, out, progress,
                 extras=TrainExtras(validation, loader or LoaderConfig(), force, budget=budget))


def mean_input_voxels(samples: Samples, at_most: int = 1024) -> float:
    """Mean input voxels of ``at_most`` evenly spaced training samples (all, if fewer)."""
    if not len(samples):
        raise ConfigError("no training samples: cannot measure their voxels")
    picks = np.unique(np.linspace(0, len(samples) - 1, min(at_most, len(samples))).round())
    load = samples.cache.load if isinstance(samples, CachedSamples) else samples.__getitem__
    return float(np.mean([len(load(int(i)).coords_m3) for i in picks]))


def _samples(frames, spec, pre, center, stride, out: Path, data: DataConfig, progress: bool,
             ctx: DistContext):
    """In memory (today's path) or streamed; process 0 writes the cache, the others wait."""
    if ctx.main and (data.stream or data.cache_workers > 1):
        build_cache(frames, spec, pre, center, stride, out / "cache", data.augment,
                    data.cache_workers, data.compress, progress)
    ctx.barrier()
    fresh = (FreshCopies(tuple(frames), spec, pre, center, stride, data.augment,
                         data.fresh_copy_prob) if data.fresh_copy_prob else None)
    if not data.stream:
        samples = prepare_samples(frames, spec, pre, center, stride, out / "cache", progress,
                                  data.augment)
        return samples if fresh is None else FreshSamples(samples, fresh)
    cache = build_cache(frames, spec, pre, center, stride, out / "cache", data.augment,
                        progress=False)
    return CachedSamples(cache, fresh)
