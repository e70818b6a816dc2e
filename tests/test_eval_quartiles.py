"""Poses and scene errors per reliability group (leader.eval.quartiles, supplementary Table S3)."""

from __future__ import annotations

from dataclasses import FrozenInstanceError
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from leader.data.sequence import Frame
from leader.errors import PoseError
from leader.eval.quartiles import GroupResult, reliability_group_study
from leader.eval.yaw import scene_residuals
from leader.geometry.se3 import make_pose, pose_error, rot_z
from leader.pose import reliability_groups
from leader.preprocess import PreprocessConfig
from leader.relocalizer import Relocalizer
from tests import scenes
from tests.fitting import overfit_tiny

PRE = PreprocessConfig(rectifier="none")
T_GT = make_pose(rot_z(0.4), [12.0, -3.0, 1.0])
SHIFT = make_pose(np.eye(3), [0.0, 4.0, 0.0])  # the second frame's ground truth, 4 m off


class _Scans:
    """The part of a DatasetSpec the study reads: scans by path."""

    def __init__(self, scans: dict[Path, np.ndarray]) -> None:
        self.scans = scans

    def read_scan(self, path: Path) -> SimpleNamespace:
        pts = self.scans[path]
        return SimpleNamespace(points=pts[:, :3], intensity=pts[:, 3])


@pytest.fixture(scope="module")
def fitted():
    scan = scenes.scan(seed=5, columns=300, max_range=40.0)
    model, center, _ = overfit_tiny([scan], [T_GT], PRE, steps=60, lr=1e-2)
    spec = _Scans({Path("a"): scan})
    frames = [Frame("s", 0, T_GT, Path("a")), Frame("s", 1, T_GT @ SHIFT, Path("a"))]
    return Relocalizer(model, center, PRE), spec, frames, scan


def test_each_group_is_solved_and_scored_alone(fitted):
    reloc, spec, frames, scan = fitted
    got = reliability_group_study(reloc, spec, frames, parts=4, progress=False)
    assert [g.group for g in got] == [0, 1, 2, 3]
    assert [g.label for g in got] == ["0-25% (highest)", "25-50%", "50-75%", "75-100% (lowest)"]
    # what the study should find, from the relocalizer's own pieces, frame by frame
    pred = reloc.predict(scan)
    groups = reliability_groups(pred.reliability, 4)
    for g, result in zip(groups, got, strict=True):
        per_frame = [pose_error(reloc.solve_subset(pred, g), f.pose_44) for f in frames]
        np.testing.assert_allclose(result.metrics.mean_translation_m,
                                   np.mean([t for t, _ in per_frame]), rtol=1e-9)
        np.testing.assert_allclose(result.metrics.mean_rotation_deg,
                                   np.mean([r for _, r in per_frame]), rtol=1e-9)
        medians = [np.median(scene_residuals(pred, f.pose_44)[g]) for f in frames]
        assert result.median_scene_error_m == pytest.approx(np.median(medians))
        assert result.parts == 4 and result.metrics.frames == 2
    # the second frame's truth is 4 m off: every group's pose misses it by ~4 m
    assert all(g.metrics.median_translation_m > 1.5 for g in got)
    # a scan the network was fitted to: the reliable quarter has the smaller errors
    assert got[0].median_scene_error_m < got[-1].median_scene_error_m


def test_labels_for_other_splits():
    def labels(parts):
        return [GroupResult(g, parts, None, 0.0).label for g in range(parts)]  # type: ignore[arg-type]

    assert labels(3) == ["0-33% (highest)", "33-66%", "66-100% (lowest)"]
    assert labels(2) == ["0-50% (highest)", "50-100% (lowest)"]
    assert labels(1) == ["0-100% (highest)"]
    with pytest.raises(FrozenInstanceError):
        GroupResult(0, 1, None, 0.0).group = 1  # type: ignore[arg-type, misc]


class _FailingSolver(Relocalizer):
    """Predicts like the fitted relocalizer; no subset of it can be solved."""

    def solve_subset(self, pred, indices):
        raise PoseError("no pose from this subset")


def test_a_group_without_a_pose_counts_as_failed_but_keeps_its_scene_error(fitted):
    reloc, spec, frames, _ = fitted
    failing = _FailingSolver(reloc.model, reloc.scene_center, PRE)
    got = reliability_group_study(failing, spec, frames[:1], parts=2, progress=False)
    for g in got:
        # means are over solved frames (none here); the failure is an inf error
        assert g.metrics.failures == 1 and np.isnan(g.metrics.mean_translation_m)
        assert np.isinf(g.metrics.p99_translation_m)
        assert np.isfinite(g.median_scene_error_m)
    assert got[0].as_dict()["label"] == "0-50% (highest)"
    assert got[1].as_dict()["metrics"]["failures"] == 1


class _NoPrediction(Relocalizer):
    def predict(self, points_xyzi):
        raise PoseError("too few points")


def test_a_frame_without_a_prediction_fails_every_group(fitted):
    reloc, spec, frames, _ = fitted
    failing = _NoPrediction(reloc.model, reloc.scene_center, PRE)
    got = reliability_group_study(failing, spec, frames, parts=3, progress=False)
    assert len(got) == 3
    for g in got:
        assert g.metrics.failures == 2 and g.metrics.frames == 2
        assert np.isnan(g.median_scene_error_m)  # no frame has a scene error


def test_defaults_are_table_s3s_quartiles_with_a_progress_bar(fitted, capsys):
    reloc, spec, frames, _ = fitted
    got = reliability_group_study(reloc, spec, frames[:1])
    assert len(got) == 4 and got[-1].label == "75-100% (lowest)"
    assert "quartiles" in capsys.readouterr().err
    reliability_group_study(reloc, spec, frames[:1], progress=False)
    assert "quartiles" not in capsys.readouterr().err
