"""Scene-coordinate error medians (leader.eval.scene): all voxels and the reliable half.

The network's targets are built from its own eval-mode predictions plus offsets of known
lengths, so the expected medians are known without re-running the function's arithmetic.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from leader.data.learning import TrainingSample
from leader.eval.scene import median_errors, scene_errors
from leader.model import LeaderNet, make_config
from leader.preprocess import PreprocessConfig, preprocess_scan
from tests import scenes

PRE = PreprocessConfig(rectifier="none")


def _kept(n: int, ratio: float = 0.5, least: int = 50) -> int:
    """How many voxels the selection keeps: k = max(min(least, N), int(ratio N))."""
    return max(min(least, n), int(ratio * n))


def _brute_reliable_median(err: np.ndarray, score: np.ndarray, ratio: float, least: int) -> float:
    """Median error of the k highest scores."""
    k = _kept(len(err), ratio, least)
    ranked = sorted(range(len(err)), key=lambda i: (-score[i], i))
    return float(np.median(err[ranked[:k]]))


def test_median_errors_against_a_brute_force():
    rng = np.random.default_rng(4)
    errors = [rng.exponential(1.0, n) for n in (7, 120, 301, 40, 90)]
    scores = [rng.normal(size=len(e)) for e in errors]
    got = median_errors(errors, scores, select_ratio=0.3, min_points=50)
    assert got.scans == 5
    assert got.median_m == pytest.approx(np.median([np.median(e) for e in errors]))
    expected = np.median([_brute_reliable_median(e, s, 0.3, 50)
                          for e, s in zip(errors, scores, strict=True)])
    assert got.reliable_median_m == pytest.approx(expected)


def test_median_errors_reliable_half_is_the_low_error_half_when_scores_say_so():
    err = np.arange(1.0, 201.0)  # the most reliable voxels have the smallest errors
    got = median_errors([err], [-err], select_ratio=0.5, min_points=10)
    assert got.median_m == pytest.approx(100.5)
    assert got.reliable_median_m == pytest.approx(50.5)  # median of 1..100
    # fewer voxels than min_points: every voxel is kept
    small = median_errors([err[:8]], [-err[:8]], select_ratio=0.5, min_points=50)
    assert small.reliable_median_m == pytest.approx(4.5)


def _network() -> tuple[LeaderNet, list]:
    """A tiny net whose BatchNorm running statistics differ from its batch statistics."""
    torch.manual_seed(0)
    model = LeaderNet(make_config("tiny", coordinate_scale=10.0, projection=PRE.projection))
    scans = [preprocess_scan(scenes.scan(seed=s, columns=600, max_range=40.0), PRE)
             for s in (1, 2, 3)]
    model.train()
    with torch.no_grad():  # move the BatchNorm running statistics off their initial values
        for _ in range(3):
            model(model.make_input([torch.from_numpy(p.coords_m3) for p in scans],
                                   [torch.from_numpy(p.features_m3) for p in scans]))
    return model, scans


@pytest.fixture(scope="module")
def network_and_samples():
    """A tiny net and three samples whose targets miss its eval-mode output by known lengths.

    In each scan the voxel of reliability rank j (0: highest u) misses by (j + 1) * scale_s:
    scale 1, 2 and 3 for the three scans.
    """
    model, scans = _network()
    model.eval()
    samples, sizes = [], []
    rng = np.random.default_rng(0)
    for scale, p in zip((1.0, 2.0, 3.0), scans, strict=True):
        with torch.no_grad():
            out = model(model.make_input([torch.from_numpy(p.coords_m3)],
                                         [torch.from_numpy(p.features_m3)]))
        pred = out.xyz_m3.double().numpy()
        u = out.u_m.double().numpy()
        rank = np.empty(len(u), dtype=np.int64)
        rank[np.argsort(-u, kind="stable")] = np.arange(len(u))
        dirs = rng.normal(size=pred.shape)
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        targets = pred + dirs * ((rank + 1) * scale)[:, None]
        samples.append(TrainingSample(p.coords_m3, p.features_m3,
                                      out.coords_m4[:, 1:].numpy(),
                                      targets.astype(np.float32), f"scan{scale:g}"))
        sizes.append(len(u))
    model.train()
    return model, samples, sizes


def test_scene_errors_are_those_of_the_eval_mode_output(network_and_samples):
    model, samples, sizes = network_and_samples
    got = scene_errors(model, samples, loss="trr", select_ratio=0.5, min_points=50)
    # the middle scan (scale 2) holds both medians; errors are 2 (j + 1), j = 0 .. N - 1
    n = sizes[1]
    k = _kept(n)
    assert got.scans == 3
    assert got.median_m == pytest.approx(2 * np.median(np.arange(1, n + 1)), rel=1e-4)
    assert got.reliable_median_m == pytest.approx(2 * np.median(np.arange(1, k + 1)), rel=1e-4)
    assert model.training  # the caller's mode is restored


def test_scene_errors_use_the_losss_reliability(network_and_samples):
    model, samples, sizes = network_and_samples
    # the matching loss reads -u as reliability: its reliable half is the worst half here
    got = scene_errors(model, samples, loss="matching", select_ratio=0.5, min_points=50)
    n = sizes[1]
    k = _kept(n)
    assert got.reliable_median_m == pytest.approx(2 * np.median(np.arange(n - k + 1, n + 1)),
                                                  rel=1e-4)
    model.eval()
    scene_errors(model, samples)
    assert not model.training  # an eval-mode model stays in eval mode
    model.train()


def test_scene_errors_refuse_an_unknown_loss(network_and_samples):
    from leader.errors import ConfigError

    model, samples, _ = network_and_samples
    with pytest.raises(ConfigError, match="loss"):
        scene_errors(model, samples, loss="l2")


def test_defaults_are_the_solvers_selection():
    import inspect

    from leader.relocalizer import InferenceConfig

    solver = InferenceConfig()
    for fn in (scene_errors, median_errors):
        params = inspect.signature(fn).parameters
        assert params["select_ratio"].default == solver.select_ratio
        assert params["min_points"].default == solver.min_points
    err = np.arange(1.0, 61.0)  # 60 voxels: k = max(min(50, 60), 30) = 50
    assert median_errors([err], [-err]).reliable_median_m == pytest.approx(25.5)


def test_median_errors_records_are_frozen_and_lists_must_pair():
    from dataclasses import FrozenInstanceError

    got = median_errors([np.ones(3)], [np.zeros(3)])
    with pytest.raises(FrozenInstanceError):
        got.scans = 2  # type: ignore[misc]
    with pytest.raises(ValueError):
        median_errors([np.ones(3), np.ones(4)], [np.zeros(3)])
