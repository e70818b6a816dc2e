"""Evaluation loop and metrics on a tiny NCLT-layout dataset written by the format writers."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from leader.data.formats.ground_truth_h5 import write_sgloc_h5
from leader.data.formats.nclt import write_velodyne_sync
from leader.data.sequence import sequence_frames
from leader.data.specs import load_spec
from leader.errors import PoseError
from leader.eval import compute_metrics, evaluate
from leader.geometry.se3 import make_pose, rot_z, transform
from tests import scenes


def test_metrics_by_hand():
    m = compute_metrics([0.2, 0.4, 3.0, np.inf], [1.0, 2.0, 3.0, np.inf])
    assert m.frames == 4 and m.failures == 1
    assert m.mean_translation_m == pytest.approx(3.6 / 3)
    assert m.median_translation_m == pytest.approx(0.4)
    assert m.mean_rotation_deg == pytest.approx(2.0)
    assert m.within_m == {"0.5": 0.5, "1": 0.5, "5": 0.75}
    assert m.p99_translation_m == np.inf


class _KnownOffset:
    """Returns the ground-truth pose moved by 0.1 m, and scene coordinates 0.3 m off where the
    ground truth puts their (identity-rectified) voxels on the selected half; fails on one."""

    def __init__(self, poses_by_x):
        self.poses = poses_by_x

    def predict(self, xyzi):
        key = round(float(xyzi[0, 3]))
        if key == 2:
            raise PoseError("no support")
        pose = self.poses[key].copy()
        pose[0, 3] += 0.1
        local_k3 = np.array([[1.0, 0, 0], [0, 2, 0], [0, 0, 3], [4, 4, 0]])
        scene_k3 = transform(self.poses[key], local_k3)
        scene_k3[:2, 1] += 0.3  # the selected half
        scene_k3[2:, 1] += 5.0  # the rest, left out of the residual
        return SimpleNamespace(pose=pose, timings_ms={"total": 1.0}, T_plane=np.eye(4),
                               local_points=local_k3, scene_coords=scene_k3,
                               reliability=np.array([4.0, 3.0, 2.0, 1.0], dtype=np.float32),
                               selected=np.array([True, True, False, False]))


@pytest.fixture
def dataset(tmp_path):
    spec = load_spec("synthetic-nclt")
    seq = spec.test[0]
    poses = np.stack([make_pose(rot_z(0.1 * k), [k, 0.0, 0.0]) for k in range(4)])
    stamps = np.array([1_000_000 + 200_000 * k for k in range(4)], dtype=np.int64)
    for k, t in enumerate(stamps):
        pts = scenes.scan(seed=k, columns=200)
        intensity = np.full(len(pts), k, dtype=np.uint8)  # tags the frame for the fake
        write_velodyne_sync(spec.scan_path(tmp_path, seq, int(t)), pts[:, :3], intensity,
                            np.zeros(len(pts), dtype=np.uint8))
    write_sgloc_h5(spec.ground_truth_path(tmp_path, seq), stamps, poses)
    return spec, tmp_path, seq, poses


def test_evaluate_writes_errors_summary_and_plots(dataset, tmp_path):
    spec, root, seq, poses = dataset
    frames = sequence_frames(spec, root, seq)
    assert len(frames) == 4
    report = evaluate(_KnownOffset(dict(enumerate(poses))), spec, frames, tmp_path / "out",
                      progress=False)
    t = [r.translation_error_m for r in report.frames]
    assert t[2] == np.inf and np.allclose([t[0], t[1], t[3]], 0.1)
    assert report.overall.failures == 1
    assert (tmp_path / "out" / "errors.csv").read_text().count("\n") == 5
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["overall"]["mean_translation_m"] == pytest.approx(0.1)
    assert summary["median_selected_residual_m"] == pytest.approx(0.3)
    assert np.isnan(report.frames[2].selected_residual_m)
    assert (tmp_path / "out" / f"trajectory_{seq}.png").stat().st_size > 1000
    for figure in ("position_error_cdf", "scene_error_by_reliability", "scene_error_histogram"):
        assert (tmp_path / "out" / f"{figure}.png").stat().st_size > 1000, figure
    np.testing.assert_allclose(report.frames[0].scene_errors_m, [0.3, 0.3, 5.0, 5.0], atol=1e-6)
