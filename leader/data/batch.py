"""A training batch of sparse scans: what the collate function of the data loader returns."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from leader.data.learning import TrainingSample
from leader.sparse import CoordinateSpace


@dataclass
class ScanBatch:
    """Scans laid end to end: per-scan voxel coordinates, all features, all targets.

    ``spaces`` holds each scan's coordinate space when the loader built them (neighbour maps
    included), else None and the trainer builds them.
    """

    names: list[str]
    coords: list[torch.Tensor]  # per scan (M_b, 3) int64
    feats_n3: torch.Tensor  # (sum M_b, 3) float32, scan after scan
    targets_k3: torch.Tensor  # (sum K_b, 3) float32, encoder-output voxels scan after scan
    spaces: list[CoordinateSpace] | None = None

    def __len__(self) -> int:
        return len(self.names)

    def pin_memory(self) -> ScanBatch:
        """Page-locked copies of the dense tensors (DataLoader ``pin_memory``, CUDA)."""
        return ScanBatch(self.names, [c.pin_memory() for c in self.coords],
                         self.feats_n3.pin_memory(), self.targets_k3.pin_memory(), self.spaces)


def collate_scans(items: Sequence[tuple[TrainingSample, CoordinateSpace | None]]
                  ) -> ScanBatch:
    """Batch ``(sample, space or None)`` pairs; spaces are kept only when every item has one."""
    samples = [s for s, _ in items]
    spaces = [sp for _, sp in items]
    return batch_samples(samples, spaces if all(sp is not None for sp in spaces) else None)


def batch_samples(samples: Sequence[TrainingSample],
                  spaces: list[CoordinateSpace] | None = None,
                  names: list[str] | None = None) -> ScanBatch:
    """Samples laid end to end (features and targets concatenated once); names default to
    the samples' own."""
    return ScanBatch(
        names if names is not None else [s.name for s in samples],
        [torch.from_numpy(s.coords_m3) for s in samples],
        torch.from_numpy(np.concatenate([s.features_m3 for s in samples])),
        torch.from_numpy(np.concatenate([s.targets_k3 for s in samples])),
        spaces)
