"""Which scans each optimizer step trains on, in every process.

An epoch is a permutation drawn from (seed, epoch) cut into global batches of ``batch_size``;
process ``rank`` of ``world`` takes its contiguous share of every global batch. One process
and N processes therefore train on the same global batches in the same order, and a resumed
run replays an epoch from any batch. (``torch.utils.data.DistributedSampler`` shards the
permutation before batching, so its global batches change with the number of processes.)
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np


def epoch_batches(n: int, batch_size: int, seed: int, epoch: int, min_size: int = 1
                  ) -> list[np.ndarray]:
    """Global batches of an epoch; a last batch with fewer than ``min_size`` scans is dropped
    (N processes need at least one scan each)."""
    order = np.random.default_rng([seed, epoch]).permutation(n)
    batches = [order[i:i + batch_size] for i in range(0, n, batch_size)]
    return [b for b in batches if len(b) >= min_size]


def rank_share(batch: np.ndarray, rank: int, world: int) -> np.ndarray:
    """The contiguous part of a global batch that process ``rank`` trains on."""
    return np.array_split(batch, world)[rank]


class DistributedBatchSampler:
    """Batch sampler (for ``torch.utils.data.DataLoader``) of one process's shares.

    Yields lists of ``(index, epoch)`` keys, so the dataset can draw per-epoch augmentation
    from the key alone (workers may be persistent and never see a ``set_epoch``).
    """

    def __init__(self, n: int, batch_size: int, seed: int, rank: int = 0, world: int = 1
                 ) -> None:
        self.n, self.batch_size, self.seed, self.rank, self.world = (
            n, batch_size, seed, rank, world)
        self.epoch, self.start = 0, 0

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        """Iterate epoch ``epoch`` from its global batch ``start`` on."""
        self.epoch, self.start = epoch, start

    def global_batches(self) -> list[np.ndarray]:
        return epoch_batches(self.n, self.batch_size, self.seed, self.epoch, self.world)

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        for batch in self.global_batches()[self.start:]:
            yield [(int(i), self.epoch) for i in rank_share(batch, self.rank, self.world)]

    def __len__(self) -> int:
        return max(0, len(self.global_batches()) - self.start)
