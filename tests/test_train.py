"""The training loop: it learns, it resumes exactly, it writes its config and checkpoint."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from leader.checkpoint import load_checkpoint
from leader.data.learning import output_coords, prepare_sample, scene_center
from leader.errors import ConfigError
from leader.geometry.se3 import make_pose, rot_z
from leader.preprocess import PreprocessConfig
from leader.train import TrainConfig, train
from tests import scenes

PRE = PreprocessConfig(rectifier="none")


@pytest.fixture(scope="module")
def samples():
    poses = [make_pose(rot_z(0.3 * k), [10.0 * k, 5.0, 0.0]) for k in range(3)]
    center = scene_center(np.stack(poses), 100.0, "mean")
    out = []
    for k, T in enumerate(poses):
        scan = scenes.scan(seed=k, columns=500, max_range=40.0)
        out.append(prepare_sample(scan, T, PRE, center, 16))
    return out, center


def _config(**kw):
    base = dict(preset="tiny", epochs=4, batch_size=2, lr=3e-3, coordinate_scale=10.0, seed=1)
    base.update(kw)
    return TrainConfig(**base)


def test_output_coords_match_the_network(samples):
    s, _ = samples
    from leader.model import LeaderNet, make_config

    net = LeaderNet(make_config("tiny")).eval()
    with torch.no_grad():
        out = net(net.make_input([torch.from_numpy(s[0].coords_m3)],
                                 [torch.from_numpy(s[0].features_m3)]))
    assert np.array_equal(out.coords_m4[:, 1:].numpy(), s[0].out_coords_k3)
    assert np.array_equal(output_coords(s[0].coords_m3, 16), s[0].out_coords_k3)


def test_training_lowers_the_loss_and_writes_results(samples, tmp_path):
    """A fixed batch (all three scans in every step), so successive losses differ only by
    learning, not by which scans were drawn."""
    s, center = samples
    result = train(_config(batch_size=3, epochs=8), s, PRE, center, tmp_path, progress=False)
    assert result.steps == 8
    # Measured on this batch, seeds 1-3: last/first 0.38, 0.36, 0.41, every step lower (the
    # smallest drop 0.57 on losses ~10); with shuffled batches of 2 successive losses jumped by
    # up to +30 % (20.2 -> 26.4), which is why the margins are taken on a fixed batch.
    assert result.losses[-1] < 0.6 * result.losses[0], result.losses
    assert np.all(np.diff(result.losses) < 0), result.losses
    saved = json.loads((tmp_path / "train_config.json").read_text())
    assert saved["preset"] == "tiny" and saved["epochs"] == 8 and saved["batch_size"] == 3
    ckpt = load_checkpoint(result.checkpoint)
    np.testing.assert_array_equal(ckpt.scene_center, center)
    assert ckpt.extra["steps"] == 8


def test_resume_gives_the_same_weights_as_one_run(samples, tmp_path):
    s, center = samples
    straight = train(_config(max_steps=5), s, PRE, center, tmp_path / "a", progress=False)
    # Interrupted after 3 steps (mid-epoch, the state is saved every step), then resumed.
    train(_config(max_steps=3, checkpoint_every=1), s, PRE, center, tmp_path / "b",
          progress=False)
    resumed = train(_config(max_steps=5), s, PRE, center, tmp_path / "b", progress=False)
    assert resumed.steps == 5
    for (k, a), b in zip(straight.model.state_dict().items(),
                         resumed.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert resumed.losses == straight.losses


@pytest.fixture
def poisoned_empty():
    """torch.empty and friends return NaN-filled memory while this fixture is active."""
    import torch.utils.deterministic as det

    was_det, was_fill = torch.are_deterministic_algorithms_enabled(), det.fill_uninitialized_memory
    torch.use_deterministic_algorithms(True, warn_only=True)
    det.fill_uninitialized_memory = True
    yield
    det.fill_uninitialized_memory = was_fill
    torch.use_deterministic_algorithms(was_det)


def test_no_step_reads_memory_it_never_wrote(samples, tmp_path, poisoned_empty):
    """Every buffer the engine allocates uninitialised (pair products, pooled outputs) is
    written before it is read: with NaN in every fresh buffer, the losses of a few steps are
    the ones of a normal run, bit for bit (one stale row makes a loss NaN: training stops)."""
    import torch.utils.deterministic as det

    s, center = samples
    poisoned = train(_config(max_steps=3), s, PRE, center, tmp_path / "nan", progress=False)
    det.fill_uninitialized_memory = False
    plain = train(_config(max_steps=3), s, PRE, center, tmp_path / "plain", progress=False)
    assert all(math.isfinite(v) for v in poisoned.losses), poisoned.losses
    assert poisoned.losses == plain.losses


def test_bad_config_raises():
    with pytest.raises(ConfigError):
        TrainConfig(loss="nope")
    with pytest.raises(ConfigError):
        TrainConfig(batch_size=0)
    assert math.isclose(TrainConfig().lr, 1e-3)
