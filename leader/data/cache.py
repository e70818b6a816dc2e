"""The on-disk preprocessing cache of a training set, written once by parallel processes.

One ``.npz`` file per sample (recorded scan or moved copy) under a folder keyed by the
preprocessing, the scene centre and the encoder stride (:func:`leader.data.learning.cache_dir`),
the same files :func:`leader.data.learning.prepare_samples` reads and writes. Every file is
written atomically, so an interrupted build resumes with the files that are missing. Files are
zip-compressed when asked (``compress``): coordinates and targets shrink to about half, at a
decompression cost measured in BENCHMARKS.md.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from leader.data.augment import NO_AUGMENT, AugmentConfig
from leader.data.learning import (
    F64,
    TrainingSample,
    cache_dir,
    load_sample,
    prepare_copy,
    sample_name,
    save_sample,
)
from leader.data.sequence import Frame
from leader.data.specs import DatasetSpec
from leader.preprocess import PreprocessConfig


@dataclass(frozen=True)
class CacheEntry:
    """One cached sample: its name (the file stem), its frame and which copy of it."""

    name: str
    frame: int
    copy: int


@dataclass(frozen=True)
class SampleCache:
    """A finished cache: the folder and its entries in training order (frame, copy)."""

    folder: Path
    entries: tuple[CacheEntry, ...]

    def __len__(self) -> int:
        return len(self.entries)

    def path(self, i: int) -> Path:
        return self.folder / f"{self.entries[i].name}.npz"

    def load(self, i: int) -> TrainingSample:
        return load_sample(self.path(i))


@dataclass(frozen=True)
class _FrameJob:
    """What one worker process needs to write the missing copies of one frame."""

    frame: Frame
    copies: tuple[int, ...]
    spec: DatasetSpec
    preprocess: PreprocessConfig
    center_3: F64
    stride: int
    augment: AugmentConfig
    folder: Path
    compress: bool


def _write_frame(job: _FrameJob) -> int:
    scan = job.spec.read_scan(job.frame.path)
    for copy in job.copies:
        sample = prepare_copy(scan, job.frame, copy, job.augment, job.preprocess,
                              job.center_3, job.stride)
        save_sample(job.folder / f"{sample.name}.npz", sample, job.compress)
    return len(job.copies)


def build_cache(frames: Sequence[Frame], spec: DatasetSpec, preprocess: PreprocessConfig,
                center_3: F64, stride: int, cache_root: Path, augment: AugmentConfig = NO_AUGMENT,
                workers: int = 1, compress: bool = False, progress: bool = True) -> SampleCache:
    """Preprocess every sample that the cache lacks, in ``workers`` processes; resumable."""
    folder = cache_dir(Path(cache_root), preprocess, center_3, stride)
    folder.mkdir(parents=True, exist_ok=True)
    entries, jobs = [], []
    for k, f in enumerate(frames):
        names = [sample_name(f, augment, c) for c in range(1 + augment.copies)]
        entries += [CacheEntry(n, k, c) for c, n in enumerate(names)]
        missing = tuple(c for c, n in enumerate(names) if not (folder / f"{n}.npz").is_file())
        if missing:
            jobs.append(_FrameJob(f, missing, spec, preprocess, center_3, stride, augment,
                                  folder, compress))
    bar = tqdm(total=sum(len(j.copies) for j in jobs), desc="preprocess", unit="scan",
               disable=not progress)
    with bar:
        for done in _map(_write_frame, jobs, workers):
            bar.update(done)
    return SampleCache(folder, tuple(entries))


def _map(fn, jobs: list, workers: int):
    """``fn`` over ``jobs`` in this process or in ``workers`` spawned processes, in order.

    Spawned, not forked: the parent may hold OpenMP and numba thread pools that a fork copies
    in an unusable state.
    """
    if workers <= 1 or len(jobs) <= 1:
        yield from map(fn, jobs)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=context) as pool:
        yield from pool.map(fn, jobs, chunksize=max(1, len(jobs) // (8 * workers)))
