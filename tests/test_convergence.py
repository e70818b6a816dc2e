"""End to end on generated files: synthetic NCLT-layout data -> training -> relocalization.

The tiny network, trained for 150 steps on 24 frames of the nclt-tiny preset, must relocalize
those frames to metres, where a network trained for one epoch is off by tens of metres or fails.
Measured spread of the trained result (training seeds 20 and 21, two noise realizations of the
data): mean 1.7-3.2 m and 3.2-6.6 deg, so the bounds are 4 m and 8 deg.
"""

from __future__ import annotations

import numpy as np
import pytest

from leader.data.specs import load_spec
from leader.eval.workflow import EvalConfig, evaluate_checkpoint
from leader.train import TrainConfig
from leader.train.workflow import DataConfig, train_on_dataset

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from synth.generate import generate, make_config

    root = tmp_path_factory.mktemp("nclt_tiny")
    generate(make_config("nclt-tiny", 0, max_frames=12), root, progress=False)
    spec = load_spec("synthetic-nclt")

    def run(epochs: int):
        cfg = TrainConfig(preset="tiny", epochs=epochs, batch_size=4, lr=1e-3, lr_gamma=1.0,
                          coordinate_scale=20.0, seed=20)
        out = tmp_path_factory.mktemp(f"run{epochs}")
        return train_on_dataset(spec, root, out, cfg, DataConfig(center_mode="mean"),
                                progress=False)

    return spec, root, run(25), run(1)


def test_loss_falls(trained):
    _, _, result, _ = trained
    assert result.steps == 150
    assert np.mean(result.losses[-6:]) < 0.3 * np.mean(result.losses[:6])


def test_trained_network_relocalizes_its_frames(trained):
    spec, root, result, barely = trained
    report = evaluate_checkpoint(result.checkpoint, spec, root, None,
                                 EvalConfig(split="train"), progress=False)
    assert report.overall.frames == 24 and report.overall.failures == 0
    assert report.overall.mean_translation_m < 4.0, report.overall
    assert report.overall.mean_rotation_deg < 8.0, report.overall
    # Control: after one epoch the same pipeline is far off (or fails on some frames).
    early = evaluate_checkpoint(barely.checkpoint, spec, root, None, EvalConfig(split="train"),
                                progress=False)
    assert early.overall.failures > 0 or early.overall.mean_translation_m > 10.0, early.overall
