"""Where a process's training batches come from: samples in memory, or the streamed cache.

Both give :class:`leader.data.batch.ScanBatch` es of this process's share of the same global
batches (:mod:`leader.train.sampler`), with every scan's coordinate space attached.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Protocol

import numpy as np
import torch
from torch.utils.data import DataLoader

from leader.data.batch import ScanBatch, batch_samples
from leader.data.learning import TrainingSample
from leader.data.stream import (
    CachedSamples,
    FreshCopies,
    FreshDraws,
    FreshKeys,
    LoaderConfig,
    SpaceBuilder,
    as_list,
    make_loader,
)
from leader.model import LeaderNet
from leader.sparse import BatchedSpace, CoordinateSpace, SparseTensor
from leader.train.sampler import DistributedBatchSampler, epoch_batches, rank_share


class BatchSource(Protocol):
    def global_batches(self, epoch: int) -> list[np.ndarray]: ...

    def batches(self, epoch: int, start: int) -> Iterator[ScanBatch]: ...

    def name(self, i: int) -> str: ...


class ScanSpaces:
    """One coordinate space per training scan, kept so its neighbour maps are built once."""

    def __init__(self, model: LeaderNet, samples: Sequence[TrainingSample], keep: bool) -> None:
        self.model, self.samples, self.keep = model, samples, keep
        self._spaces: dict[int, CoordinateSpace] = {}

    def __getitem__(self, i: int) -> CoordinateSpace:
        if i in self._spaces:
            return self._spaces[i]
        space = self.model.scan_space(torch.from_numpy(self.samples[i].coords_m3))
        if self.keep:
            self._spaces[i] = space
        return space


class FreshFeed:
    """The fresh moved copies of coming in-memory batches, preprocessed by DataLoader workers."""

    def __init__(self, fresh: FreshCopies, model: LeaderNet, sample: TrainingSample,
                 loader: LoaderConfig) -> None:
        self.fresh, self.model, self.keys = fresh, model, FreshKeys()
        workers = loader.workers
        spaces = worker_spaces(model, sample, loader) if workers else None
        self.loader = DataLoader(FreshDraws(fresh, spaces), batch_sampler=self.keys,
                                 num_workers=workers, collate_fn=as_list,
                                 persistent_workers=workers > 0,
                                 prefetch_factor=loader.prefetch if workers else None)

    def epoch(self, shares: list[np.ndarray], epoch: int
              ) -> Iterator[dict[int, tuple[TrainingSample, CoordinateSpace]]]:
        """Per share of ``epoch``: its fresh samples (with spaces) by sample index."""
        chosen = [[int(i) for i in idx if self.fresh.chosen(*self.fresh.slot(int(i)), epoch)]
                  for idx in shares]
        self.keys.batches = [[(*self.fresh.slot(i), epoch) for i in c] for c in chosen if c]
        drawn = iter(self.loader) if self.keys.batches else iter(())
        for c in chosen:
            items = next(drawn) if c else []
            yield {i: (s, space if space is not None else
                       self.model.scan_space(torch.from_numpy(s.coords_m3)))
                   for i, (s, space) in zip(c, items, strict=True)}


class MemorySource:
    """Samples held in a list; spaces (and their maps) kept across epochs when ``keep``.

    With a :class:`FreshFeed`, the samples it draws in an epoch replace the held ones there.
    """

    def __init__(self, samples: Sequence[TrainingSample], model: LeaderNet, keep: bool,
                 batch_size: int, seed: int, rank: int = 0, world: int = 1,
                 fresh: FreshFeed | None = None) -> None:
        self.samples, self.spaces = samples, ScanSpaces(model, samples, keep)
        self.batch_size, self.seed, self.rank, self.world = batch_size, seed, rank, world
        self.fresh = fresh

    def global_batches(self, epoch: int) -> list[np.ndarray]:
        return epoch_batches(len(self.samples), self.batch_size, self.seed, epoch, self.world)

    def name(self, i: int) -> str:
        return self.samples[i].name or f"sample {i}"

    def batches(self, epoch: int, start: int) -> Iterator[ScanBatch]:
        shares = [rank_share(b, self.rank, self.world) for b in self.global_batches(epoch)[start:]]
        fresh = self.fresh.epoch(shares, epoch) if self.fresh else None
        for idx in shares:
            drawn = next(fresh) if fresh else {}
            pairs = [drawn.get(int(i)) or (self.samples[i], self.spaces[i]) for i in idx]
            names = [s.name or self.name(i) for i, (s, _) in zip(idx, pairs, strict=True)]
            yield batch_samples([s for s, _ in pairs], [space for _, space in pairs], names)


class StreamSource:
    """Batches read from the cache by DataLoader workers (neighbour maps built there on CPU)."""

    def __init__(self, dataset: CachedSamples, model: LeaderNet, loader: LoaderConfig,
                 batch_size: int, seed: int, rank: int = 0, world: int = 1) -> None:
        self.dataset, self.model = dataset, model
        self.sampler = DistributedBatchSampler(len(dataset), batch_size, seed, rank, world)
        if dataset.spaces is None:
            dataset.spaces = worker_spaces(model, dataset.cache.load(0), loader)
        self.loader = make_loader(dataset, self.sampler, loader, model.device)

    def global_batches(self, epoch: int) -> list[np.ndarray]:
        self.sampler.set_epoch(epoch)
        return self.sampler.global_batches()

    def name(self, i: int) -> str:
        return self.dataset.name(i)

    def batches(self, epoch: int, start: int) -> Iterator[ScanBatch]:
        self.sampler.set_epoch(epoch, start)
        for batch in self.loader:
            if batch.spaces is None:
                batch.spaces = [self.model.scan_space(c) for c in batch.coords]
            yield batch


def worker_spaces(model: LeaderNet, sample: TrainingSample, loader: LoaderConfig
                  ) -> SpaceBuilder | None:
    """What builds each scan's maps in the loader's workers (CPU only: CUDA builds them on
    the card in the training process), or None."""
    if model.device.type != "cpu" or not loader.worker_maps:
        return None
    net = model.config
    return SpaceBuilder(net.projection.azimuth_bins, net.encoder.cyclic,
                        record_map_keys(model, sample))


def record_map_keys(model: LeaderNet, sample: TrainingSample) -> tuple[tuple, ...]:
    """The neighbour maps one forward pass of ``model`` asks for (run once, in eval mode)."""
    space = BatchedSpace([model.scan_space(torch.from_numpy(sample.coords_m3))])
    feats = torch.from_numpy(sample.features_m3).to(space.device, model.dtype)
    was_training = model.training
    model.eval()
    with torch.no_grad():
        model(SparseTensor(feats[space.input_order], space, 1))
    model.train(was_training)
    return space.map_keys()
