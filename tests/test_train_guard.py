"""Guarded training: a NaN stops the run before it is stepped or saved, model.pt is written
after every epoch, and a resume with another configuration is refused (or forced)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from leader.checkpoint import load_checkpoint
from leader.data.learning import prepare_sample, scene_center
from leader.errors import ConfigError, TrainingError
from leader.geometry.se3 import make_pose, rot_z
from leader.preprocess import PreprocessConfig
from leader.train import TrainConfig, train
from leader.train.guard import check_gradients
from leader.train.metrics import read_metrics
from leader.train.sampler import epoch_batches
from tests import scenes

PRE = PreprocessConfig(rectifier="none")
CONFIG = TrainConfig(preset="tiny", epochs=2, batch_size=2, lr=3e-3, coordinate_scale=10.0,
                     seed=1)


@pytest.fixture(scope="module")
def samples():
    poses = [make_pose(rot_z(0.3 * k), [10.0 * k, 5.0, 0.0]) for k in range(3)]
    center = scene_center(np.stack(poses), 100.0, "mean")
    out = [dataclasses.replace(prepare_sample(scenes.scan(seed=k, columns=300, max_range=30.0),
                                              T, PRE, center, 16), name=f"scan{k}")
           for k, T in enumerate(poses)]
    return out, center


def test_nan_stops_training_and_keeps_the_last_good_state(samples, tmp_path):
    s, center = samples
    train(CONFIG, s, PRE, center, tmp_path, progress=False)  # 2 clean epochs, 4 steps
    state = (tmp_path / "train_state.pt").read_bytes()
    model = (tmp_path / "model.pt").read_bytes()
    bad = s[1]
    poisoned = list(s)
    poisoned[1] = dataclasses.replace(bad, features_m3=np.where(
        np.arange(bad.features_m3.shape[0])[:, None] == 7, np.nan, bad.features_m3
    ).astype(np.float32), name="poisoned_scan")
    batches = epoch_batches(3, 2, CONFIG.seed, 2)
    step = 5 + next(k for k, b in enumerate(batches) if 1 in b)
    with pytest.raises(TrainingError, match=rf"step {step} \(epoch 3\).*poisoned_scan"):
        train(dataclasses.replace(CONFIG, epochs=4), poisoned, PRE, center, tmp_path,
              progress=False)
    assert (tmp_path / "train_state.pt").read_bytes() == state
    assert (tmp_path / "model.pt").read_bytes() == model
    # Resuming after the fault is fixed goes on from step 4, and metrics.csv drops the rows
    # of the steps the failed run never saved.
    result = train(dataclasses.replace(CONFIG, epochs=3), s, PRE, center, tmp_path,
                   progress=False)
    assert result.steps == 6 and all(np.isfinite(result.losses))
    steps = [int(r["step"]) for r in read_metrics(tmp_path / "metrics.csv")
             if r["kind"] == "step"]
    assert steps == [1, 2, 3, 4, 5, 6]


def test_model_is_written_after_every_epoch(samples, tmp_path):
    s, center = samples
    seen = {}

    def monitor(step, seconds, model):
        path = tmp_path / "model.pt"
        seen[step] = load_checkpoint(path).extra["epochs"] if path.is_file() else None

    train(CONFIG, s, PRE, center, tmp_path, progress=False, monitor=monitor, monitor_every=1)
    assert seen[1] is None and seen[2] is None
    assert seen[3] == 1  # during epoch 2, model.pt holds the end of epoch 1
    assert load_checkpoint(tmp_path / "model.pt").extra["epochs"] == 2


def test_resume_with_another_config_is_refused_unless_forced(samples, tmp_path):
    s, center = samples
    train(dataclasses.replace(CONFIG, max_steps=1), s, PRE, center, tmp_path, progress=False)
    changed = dataclasses.replace(CONFIG, lr=1e-2, loss="mean")
    with pytest.raises(TrainingError, match=r"loss: saved 'trr', now 'mean'; lr: saved 0.003"):
        train(changed, s, PRE, center, tmp_path, progress=False)
    from leader.train.trainer import TrainExtras

    result = train(changed, s, PRE, center, tmp_path, progress=False,
                   extras=TrainExtras(force=True))
    assert result.steps == 4


def _grads(seed: int, scale: float) -> list[torch.nn.Parameter]:
    gen = torch.Generator().manual_seed(seed)
    params = [torch.nn.Parameter(torch.zeros(shape, dtype=torch.float64))
              for shape in ((3, 4), (5,), (2, 2, 2))]
    for p in params:
        p.grad = scale * torch.randn(p.shape, generator=gen, dtype=torch.float64)
    return params


def test_gradient_norm_is_global_and_clipping_bounds_it():
    params = _grads(0, 10.0)
    before = [p.grad.clone() for p in params]
    expected = float(torch.cat([g.flatten() for g in before]).norm())
    # The returned norm is the L2 norm of all gradients together, not a sum of per-tensor norms.
    assert check_gradients(params, 1, 0, ["a"]) == pytest.approx(expected, rel=1e-12)
    assert all(torch.equal(p.grad, g) for p, g in zip(params, before, strict=True))
    # Above the bound every gradient is scaled by one factor: direction kept, norm = bound.
    assert check_gradients(params, 1, 0, ["a"], max_norm=expected / 4) == pytest.approx(expected)
    for p, g in zip(params, before, strict=True):
        torch.testing.assert_close(p.grad, g / 4, rtol=1e-12, atol=0)
    # Below the bound nothing changes.
    small = _grads(1, 1e-3)
    kept = [p.grad.clone() for p in small]
    check_gradients(small, 1, 0, ["a"], max_norm=1.0)
    assert all(torch.equal(p.grad, g) for p, g in zip(small, kept, strict=True))


def test_clipped_training_logs_the_norm_and_refuses_a_negative_bound(samples, tmp_path):
    s, center = samples
    with pytest.raises(ConfigError, match="grad_clip must be >= 0"):
        dataclasses.replace(CONFIG, grad_clip=-1.0)
    free = train(CONFIG, s, PRE, center, tmp_path / "free", progress=False)
    norms = [float(r["grad_norm"]) for r in read_metrics(tmp_path / "free" / "metrics.csv")
             if r["kind"] == "step"]
    assert len(norms) == 4 and all(n > 0 for n in norms)
    # A bound below every step's norm scales each step's gradient by its own factor; Adam is
    # invariant to one constant factor, not to these, so every loss after the first differs.
    clipped = train(dataclasses.replace(CONFIG, grad_clip=norms[0] / 10), s, PRE, center,
                    tmp_path / "clipped", progress=False)
    assert clipped.losses[0] == free.losses[0]
    assert all(a != b for a, b in zip(clipped.losses[1:], free.losses[1:], strict=True))
