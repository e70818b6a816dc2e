"""The streamed pipeline: a cache written by parallel processes and resumed, a DataLoader with
workers that build the neighbour maps, fresh moved copies, and training identical to memory."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from leader.data.augment import AugmentConfig
from leader.data.cache import build_cache
from leader.data.learning import prepare_samples
from leader.data.sequence import Frame
from leader.data.stream import CachedSamples, FreshCopies, FreshSamples, LoaderConfig
from leader.geometry.se3 import make_pose, rot_z
from leader.preprocess import PreprocessConfig
from leader.train import TrainConfig, train
from leader.train.trainer import TrainExtras
from tests import scenes

PRE = PreprocessConfig(rectifier="none")
AUG = AugmentConfig(copies=1, seed=4)
CENTER = np.array([10.0, 5.0, -3.0])


@dataclasses.dataclass(frozen=True)
class _Scan:
    points: np.ndarray
    intensity: np.ndarray


class NpySpec:
    """A dataset spec stand-in: scans are .npy files of x, y, z, intensity (picklable)."""

    def read_scan(self, path: Path) -> _Scan:
        xyzi = np.load(path)
        return _Scan(xyzi[:, :3], xyzi[:, 3])


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    root = tmp_path_factory.mktemp("scans")
    out = []
    for k in range(3):
        path = root / f"{k}.npy"
        np.save(path, scenes.scan(seed=k, columns=300, max_range=30.0))
        out.append(Frame("seq", 1000 + k, make_pose(rot_z(0.3 * k), [10.0 * k, 5.0, 0.0]), path))
    return out


def test_parallel_cache_is_the_in_memory_samples_and_resumes(frames, tmp_path):
    cache = build_cache(frames, NpySpec(), PRE, CENTER, 16, tmp_path, AUG, workers=2,
                        progress=False)
    assert len(cache) == 6 and all(cache.path(i).is_file() for i in range(6))
    memory = prepare_samples(frames, NpySpec(), PRE, CENTER, 16, None, False, AUG)
    for i, m in enumerate(memory):
        c = cache.load(i)
        assert c.name == m.name
        np.testing.assert_array_equal(c.coords_m3, m.coords_m3)
        np.testing.assert_array_equal(c.targets_k3, m.targets_k3)
    kept = {i: cache.path(i).stat().st_mtime_ns for i in range(6)}
    cache.path(3).unlink()  # an interrupted build: one file missing
    again = build_cache(frames, NpySpec(), PRE, CENTER, 16, tmp_path, AUG, workers=2,
                        progress=False)
    assert again.entries == cache.entries and again.path(3).is_file()
    assert all(again.path(i).stat().st_mtime_ns == t for i, t in kept.items() if i != 3)


def test_streamed_training_equals_training_in_memory(frames, tmp_path):
    cache = build_cache(frames, NpySpec(), PRE, CENTER, 16, tmp_path / "cache", AUG,
                        progress=False)
    memory = [cache.load(i) for i in range(len(cache))]
    config = TrainConfig(preset="tiny", epochs=2, batch_size=4, lr=3e-3,
                         coordinate_scale=10.0, seed=2)
    a = train(config, memory, PRE, CENTER, tmp_path / "memory", progress=False)
    b = train(config, CachedSamples(cache), PRE, CENTER, tmp_path / "stream", progress=False,
              extras=TrainExtras(loader=LoaderConfig(workers=2)))
    assert b.losses == a.losses  # bit for bit: same batches, maps built in the workers
    for (k, x), y in zip(a.model.state_dict().items(), b.model.state_dict().values(),
                         strict=True):
        assert torch.equal(x, y), k


def test_fresh_copies_change_per_epoch_and_reproduce(frames, tmp_path):
    cache = build_cache(frames, NpySpec(), PRE, CENTER, 16, tmp_path, progress=False)
    fresh = FreshCopies(tuple(frames), NpySpec(), PRE, CENTER, 16, AUG, probability=1.0)
    data = CachedSamples(cache, fresh)
    e0, e0_again, e1 = data[(1, 0)][0], data[(1, 0)][0], data[(1, 1)][0]
    np.testing.assert_array_equal(e0.targets_k3, e0_again.targets_k3)
    assert e0.name != e1.name and e0.coords_m3.shape != cache.load(1).coords_m3.shape
    assert not np.array_equal(e0.features_m3[:50], e1.features_m3[:50])
    never = CachedSamples(cache, dataclasses.replace(fresh, probability=0.0))
    np.testing.assert_array_equal(never[(1, 5)][0].coords_m3, cache.load(1).coords_m3)


@pytest.mark.parametrize("workers", [0, 1])
def test_fresh_copies_in_memory_train_as_streamed(frames, tmp_path, workers):
    """Held samples keep their maps; the fresh ones come from the workers (or this process)
    and the run equals the streamed one with the same draws, bit for bit."""
    cache = build_cache(frames, NpySpec(), PRE, CENTER, 16, tmp_path / "cache", AUG,
                        progress=False)
    fresh = FreshCopies(tuple(frames), NpySpec(), PRE, CENTER, 16, AUG, probability=0.5)
    drawn = [fresh.chosen(*fresh.slot(i), e) for e in range(2) for i in range(len(cache))]
    assert any(drawn) and not all(drawn)  # both kinds occur in these two epochs
    memory = FreshSamples([cache.load(i) for i in range(len(cache))], fresh)
    config = TrainConfig(preset="tiny", epochs=2, batch_size=4, lr=3e-3,
                         coordinate_scale=10.0, seed=2)
    loader = TrainExtras(loader=LoaderConfig(workers=workers))
    a = train(config, memory, PRE, CENTER, tmp_path / "memory", progress=False, extras=loader)
    b = train(config, CachedSamples(cache, fresh), PRE, CENTER, tmp_path / "stream",
              progress=False, extras=TrainExtras(loader=LoaderConfig(workers=2)))
    held = train(config, memory.samples, PRE, CENTER, tmp_path / "held", progress=False)
    assert a.losses == b.losses and a.losses != held.losses
    for (k, x), y in zip(a.model.state_dict().items(), b.model.state_dict().values(),
                         strict=True):
        assert torch.equal(x, y), k
