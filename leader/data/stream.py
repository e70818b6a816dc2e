"""Training samples streamed from the on-disk cache by DataLoader worker processes.

Memory stays flat however many scans the cache holds: the dataset keeps only the cache's
entry names, each worker reads one ``.npz`` per scan and the loader keeps ``prefetch`` batches
per worker in flight. The workers also do what would otherwise stall the training step:

- *fresh moved copies* (``StreamConfig.fresh_copy_prob``): instead of a cached scan, the
  sensor-moved copy of :mod:`leader.data.augment` drawn anew for every (seed, epoch, scan),
  read from the raw scan and preprocessed in the worker;
- *neighbour maps* (``SpaceBuilder``): each scan's coordinate space with every map the
  network uses, built in the worker (on CPU) so the main process only runs the network. The
  in-memory path keeps every scan's maps across epochs instead, which the stream cannot do
  without memory growing with the dataset.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from leader.data.augment import AugmentConfig, draw_motion, move_sensor
from leader.data.batch import collate_scans
from leader.data.cache import SampleCache
from leader.data.learning import F64, TrainingSample, prepare_sample
from leader.data.sequence import Frame
from leader.data.specs import DatasetSpec
from leader.errors import ConfigError
from leader.preprocess import PreprocessConfig
from leader.sparse import CoordinateSpace

if TYPE_CHECKING:
    from leader.train.sampler import DistributedBatchSampler


@dataclass(frozen=True)
class FreshCopies:
    """How workers draw a new moved copy of a scan per epoch (picklable for the workers)."""

    frames: tuple[Frame, ...]
    spec: DatasetSpec
    preprocess: PreprocessConfig
    center_3: F64
    stride: int
    augment: AugmentConfig
    probability: float

    def __post_init__(self) -> None:
        if not 0 <= self.probability <= 1:
            raise ConfigError(f"fresh_copy_prob: expected in [0, 1], got {self.probability}")

    def slot(self, i: int) -> tuple[int, int]:
        """(frame, copy) of sample ``i`` in training order (every frame's copies together)."""
        return divmod(i, 1 + self.augment.copies)

    def chosen(self, frame: int, copy: int, epoch: int) -> bool:
        """Whether sample (frame, copy) is replaced by a fresh copy in ``epoch``."""
        if self.probability == 0:
            return False
        rng = np.random.default_rng([self.augment.seed, epoch, frame, copy, 1])
        return bool(rng.random() < self.probability)

    def draw(self, frame: int, copy: int, epoch: int) -> TrainingSample | None:
        """A fresh copy of cached sample (frame, copy) in ``epoch``, or None for the cache."""
        return self.make(frame, copy, epoch) if self.chosen(frame, copy, epoch) else None

    def make(self, frame: int, copy: int, epoch: int) -> TrainingSample:
        """The fresh copy that replaces sample (frame, copy) in ``epoch``."""
        f = self.frames[frame]
        scan = self.spec.read_scan(f.path)
        xyzi = np.column_stack([scan.points, scan.intensity])
        draw_id = 1 + self.augment.copies + epoch * (1 + self.augment.copies) + copy
        xyzi, pose = move_sensor(xyzi, f.pose_44, draw_motion(self.augment, draw_id,
                                                                f.timestamp))
        s = prepare_sample(xyzi, pose, self.preprocess, self.center_3, self.stride)
        return TrainingSample(s.coords_m3, s.features_m3, s.out_coords_k3, s.targets_k3,
                              f"{f.sequence}_{f.timestamp}_fresh{epoch}_{copy}")


@dataclass(frozen=True)
class SpaceBuilder:
    """Builds one scan's coordinate space (CPU) and the neighbour maps named by ``keys``."""

    period: int
    cyclic: bool
    keys: tuple[tuple, ...] = ()

    def __call__(self, coords_m3: np.ndarray) -> CoordinateSpace:
        c = torch.from_numpy(coords_m3)
        coords_n4 = torch.cat([torch.zeros((c.shape[0], 1), dtype=torch.int64), c], dim=1)
        return CoordinateSpace(coords_n4, self.period if self.cyclic else None).warm(self.keys)


class CachedSamples(Dataset):
    """The samples of a :class:`SampleCache`, keyed by ``(index, epoch)``."""

    def __init__(self, cache: SampleCache, fresh: FreshCopies | None = None,
                 spaces: SpaceBuilder | None = None) -> None:
        self.cache, self.fresh, self.spaces = cache, fresh, spaces

    def __len__(self) -> int:
        return len(self.cache)

    def name(self, i: int) -> str:
        return self.cache.entries[i].name

    def __getitem__(self, key: tuple[int, int] | int
                    ) -> tuple[TrainingSample, CoordinateSpace | None]:
        i, epoch = key if isinstance(key, tuple) else (key, 0)
        entry = self.cache.entries[i]
        sample = None if self.fresh is None else self.fresh.draw(entry.frame, entry.copy, epoch)
        sample = sample or self.cache.load(i)
        return sample, None if self.spaces is None else self.spaces(sample.coords_m3)


@dataclass(frozen=True)
class FreshSamples(Sequence):
    """Samples held in memory, of which ``fresh`` replaces a share by new moved copies per epoch.

    The held samples keep their neighbour maps across epochs; only the replacements are
    preprocessed, by DataLoader workers ahead of the step (:class:`FreshDraws`).
    """

    samples: Sequence[TrainingSample]
    fresh: FreshCopies

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i):
        return self.samples[i]


class FreshDraws(Dataset):
    """Fresh moved copies keyed by ``(frame, copy, epoch)``, each with its coordinate space."""

    def __init__(self, fresh: FreshCopies, spaces: SpaceBuilder | None) -> None:
        self.fresh, self.spaces = fresh, spaces

    def __len__(self) -> int:
        return len(self.fresh.frames) * (1 + self.fresh.augment.copies)

    def __getitem__(self, key: tuple[int, int, int]
                    ) -> tuple[TrainingSample, CoordinateSpace | None]:
        sample = self.fresh.make(*key)
        return sample, None if self.spaces is None else self.spaces(sample.coords_m3)


class FreshKeys:
    """Batch sampler of a :class:`FreshDraws` loader: the fresh keys of each coming batch."""

    def __init__(self) -> None:
        self.batches: list[list[tuple[int, int, int]]] = []

    def __iter__(self):
        return iter(self.batches)

    def __len__(self) -> int:
        return len(self.batches)


def as_list(items: list) -> list:
    """Collate function that keeps a batch as its list of items."""
    return items


@dataclass(frozen=True)
class LoaderConfig:
    """How batches reach the training step; none of it changes the results."""

    workers: int = 2  # DataLoader worker processes (0: load in the training process)
    prefetch: int = 2  # batches in flight per worker
    pin_memory: bool = True  # page-locked batches, when training on CUDA
    worker_maps: bool = True  # build neighbour maps in the workers (CPU training)

    def __post_init__(self) -> None:
        if self.workers < 0 or self.prefetch < 1:
            raise ConfigError(f"loader: workers must be >= 0 and prefetch >= 1, got "
                              f"{self.workers}, {self.prefetch}")


def make_loader(dataset: CachedSamples, sampler: DistributedBatchSampler, config: LoaderConfig,
                device: torch.device) -> DataLoader:
    """A DataLoader of :class:`leader.data.batch.ScanBatch` over one process's shares."""
    workers = config.workers
    return DataLoader(dataset, batch_sampler=sampler, num_workers=workers,
                      collate_fn=collate_scans, persistent_workers=workers > 0,
                      pin_memory=config.pin_memory and device.type == "cuda",
                      prefetch_factor=config.prefetch if workers else None)


def load_all(dataset: CachedSamples | Sequence[TrainingSample], indices: Sequence[int]
             ) -> list[TrainingSample]:
    """Samples by index from either kind of source, without augmentation."""
    if isinstance(dataset, CachedSamples):
        return [dataset.cache.load(i) for i in indices]
    return [dataset[i] for i in indices]
