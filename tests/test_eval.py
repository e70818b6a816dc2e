"""Evaluation loop and metrics on a tiny NCLT-layout dataset written by the format writers."""

from __future__ import annotations

import csv
import dataclasses
import json
import re
from types import SimpleNamespace

import numpy as np
import pytest

from leader.data.formats.ground_truth_h5 import write_sgloc_h5
from leader.data.formats.nclt import write_velodyne_sync
from leader.data.sequence import sequence_frames
from leader.data.specs import load_spec
from leader.errors import ConfigError, PoseError
from leader.eval import compute_metrics, evaluate
from leader.eval.metrics import planar_errors
from leader.eval.workflow import EvalConfig
from leader.geometry.se3 import make_pose, quaternion_to_matrix, rot_x, rot_z, transform
from synth.motion.mounts import nclt_points  # velodyne_sync files are z down
from tests import scenes


def test_metrics_by_hand():
    m = compute_metrics([0.2, 0.4, 3.0, np.inf], [1.0, 2.0, 3.0, np.inf])
    assert m.frames == 4 and m.failures == 1
    assert m.mean_translation_m == pytest.approx(3.6 / 3)
    assert m.median_translation_m == pytest.approx(0.4)
    assert m.mean_rotation_deg == pytest.approx(2.0)
    assert m.within_m == {"0.5": 0.5, "1": 0.5, "5": 0.75}
    assert m.p99_translation_m == np.inf
    assert m.p99_rotation_deg == np.inf and np.isnan(m.mean_xy_m)  # no planar errors given
    ok = compute_metrics([0.2, 0.4, 3.0], [1.0, 2.0, 3.0], [0.1, 0.3, 2.0], [0.5, 1.5, 4.0])
    assert ok.p99_rotation_deg == 3.0 and ok.p99_translation_m == 3.0
    assert ok.mean_xy_m == pytest.approx(2.4 / 3) and ok.median_xy_m == pytest.approx(0.3)
    assert ok.mean_yaw_deg == pytest.approx(2.0) and ok.median_yaw_deg == pytest.approx(1.5)
    # a frame fails if either error is not finite; "under" a threshold is strict
    half = compute_metrics([0.5, 2.0], [1.0, np.inf])
    assert half.failures == 1 and half.mean_translation_m == 0.5
    assert half.within_m["0.5"] == 0.0 and half.within_m["1"] == 0.5
    with pytest.raises(dataclasses.FrozenInstanceError):
        half.frames = 3


def test_planar_errors_by_hand():
    gt = make_pose(rot_z(np.deg2rad(179.0)), [1.0, 2.0, 3.0])
    # 3-4-5 in xy, 10 m off in z, turned 2 deg across +-180 and tilted in roll (not yaw)
    est = make_pose(rot_z(np.deg2rad(-179.0)) @ rot_x(0.3), [4.0, 6.0, 13.0])
    xy, yaw = planar_errors(est, gt)
    assert xy == pytest.approx(5.0) and yaw == pytest.approx(2.0)


@pytest.mark.parametrize(("field", "value", "message"), [
    ("split", "valid", "eval split: expected one of ['train', 'test'], got 'valid'"),
    ("solver", "typo", "eval solver"),
    ("yaw", "abc", "yaw: expected"),
    ("yaw", "nan", "yaw: expected"),
    ("every", 0, "eval every"),
    ("phase_passes", 0, "eval phase_passes"),
    ("select_ratio", 0.0, "eval select_ratio"),
    ("select_ratio", 1.5, "eval select_ratio"),
])
def test_eval_config_rejects_what_would_fail_silently(field, value, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        EvalConfig(**{field: value})
    assert EvalConfig(yaw="-12.5").yaw == "-12.5" and EvalConfig(yaw="random").yaw == "random"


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
        timings = {"preprocess": 1.0, "network": 2.0, "select": 0.5, "solve": 3.0 + key}
        return SimpleNamespace(pose=pose, timings_ms={**timings, "total": sum(timings.values())},
                               T_plane=np.eye(4),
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
        write_velodyne_sync(spec.scan_path(tmp_path, seq, int(t)), nclt_points(pts[:, :3]),
                            intensity, np.zeros(len(pts), dtype=np.uint8))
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
    # 4 points are fewer than eq. selection's 50-point floor: the "half" keeps all four
    assert summary["median_reliable_half_residual_m"] == pytest.approx((0.3 + 5.0) / 2)
    assert np.isnan(report.frames[2].selected_residual_m)
    assert (tmp_path / "out" / f"trajectory_{seq}.png").stat().st_size > 1000
    rows = list(csv.DictReader((tmp_path / "out" / "errors.csv").open()))
    for row, T in zip(rows, [poses[0], poses[1], None, poses[3]], strict=True):
        q = [float(row[k]) for k in ("qw", "qx", "qy", "qz")]
        if T is None:  # the failed frame
            assert np.all(np.isnan(q)) and row["xy_error_m"] == "inf"
            continue
        np.testing.assert_allclose(quaternion_to_matrix(q), T[:3, :3], atol=1e-8)
        assert float(row["xy_error_m"]) == pytest.approx(0.1)
        assert float(row["yaw_error_deg"]) == pytest.approx(0.0, abs=1e-9)
        key = round(float(T[0, 3]))
        assert [float(row[f"{k}_ms"]) for k in ("preprocess", "network", "select", "solve")
                ] == [1.0, 2.0, 0.5, 3.0 + key]
    assert summary["median_timings_ms"] == {"preprocess": 1.0, "network": 2.0, "select": 0.5,
                                            "solve": 4.0}
    assert summary["overall"]["mean_xy_m"] == pytest.approx(0.1)
    for figure in ("position_error_cdf", "scene_error_by_reliability", "scene_error_histogram",
                   "scene_error_by_range"):
        assert (tmp_path / "out" / f"{figure}.png").stat().st_size > 1000, figure
    np.testing.assert_allclose(report.frames[0].scene_errors_m, [0.3, 0.3, 5.0, 5.0], atol=1e-6)
    # the voxels' horizontal ranges, in the same (reliability) order as their errors
    np.testing.assert_allclose(report.frames[0].scene_ranges_m, [1, 2, 0, 32 ** 0.5], rtol=1e-6)
    assert summary["median_best_half_residual_m"] == pytest.approx((0.3 + 5.0) / 2)
    near, *rest = summary["scene_error_by_range"]
    assert (near["lo_m"], near["hi_m"], near["share"]) == (0.0, 10.0, 1.0)
    assert near["median_m"] == pytest.approx(2.65) and near["reliable_share"] == 1.0
    assert [b["share"] for b in rest] == [0.0] * len(rest) and rest[-1]["hi_m"] == np.inf


def test_cli_eval_on_cpu_writes_the_timing_split(dataset, tmp_path):
    """`leader eval --device cpu` end to end with an (untrained) tiny checkpoint."""
    import torch
    from typer.testing import CliRunner

    from leader.checkpoint import save_checkpoint
    from leader.cli import app
    from leader.data.formats.splits import write_split
    from leader.model.network import LeaderNet, make_config
    from leader.preprocess import PreprocessConfig

    spec, root, seq, poses = dataset
    write_split(spec.split_path(root, "test"), [seq])
    torch.manual_seed(0)
    model = LeaderNet(make_config("tiny"))
    save_checkpoint(tmp_path / "model.pt", model,
                    PreprocessConfig(projection=model.config.projection, rectifier="none"),
                    poses[:, :3, 3].mean(axis=0))
    result = CliRunner().invoke(app, ["eval", "--checkpoint", str(tmp_path / "model.pt"),
                                      "--dataset", "synthetic-nclt", "--root", str(root),
                                      "--out", str(tmp_path / "ev"), "--device", "cpu",
                                      "--solver", "ransac", "--limit", "1"])
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader((tmp_path / "ev" / "errors.csv").open()))
    assert len(rows) == 1
    solved = [r for r in rows if r["time_ms"] != "nan"]
    assert solved, "the untrained network solved no frame at all"
    for r in solved:
        stages = [float(r[f"{k}_ms"]) for k in ("preprocess", "network", "select", "solve")]
        assert all(s > 0 for s in stages)
        # each of the five numbers is written to 0.01 ms: their roundings add up to 0.025 ms
        assert sum(stages) == pytest.approx(float(r["time_ms"]), abs=5 * 0.005 + 1e-9)
        q = np.array([float(r[k]) for k in ("qw", "qx", "qy", "qz")])
        assert np.linalg.norm(q) == pytest.approx(1.0) and q[0] >= 0


def test_the_reliable_half_residual_ignores_the_solvers_share():
    from leader.eval.evaluate import EvalReport, FrameResult

    def frame(errors):
        return FrameResult("s", 0, 0.1, 0.1, np.eye(4), 1.0, selected_residual_m=7.0,
                           scene_errors_m=None if errors is None else np.float32(errors))

    # errors by descending reliability: the half is the first 100 of 200, the first 60 of 120
    frames = [frame(np.arange(200)), frame(np.r_[np.zeros(60), np.full(60, 9.0)]), frame(None)]
    report = EvalReport(frames, compute_metrics([0.1] * 3, [0.1] * 3), {})
    assert report.median_reliable_half_residual_m == pytest.approx((49.5 + 0.0) / 2)
    assert report.median_selected_residual_m == 7.0
    assert np.isnan(EvalReport([frame(None)], report.overall, {}).median_reliable_half_residual_m)


def test_the_best_half_is_what_a_perfect_ranking_would_select():
    from leader.eval.evaluate import EvalReport, FrameResult

    def frame(errors):
        return FrameResult("s", 0, 0.1, 0.1, np.eye(4), 1.0, scene_errors_m=np.float32(errors))

    # ranked backwards: the reliable half holds the largest errors, the best half the smallest
    report = EvalReport([frame(np.arange(200)[::-1])], compute_metrics([0.1], [0.1]), {})
    assert report.median_reliable_half_residual_m == pytest.approx(149.5)
    assert report.median_best_half_residual_m == pytest.approx(49.5)
    ranked = EvalReport([frame(np.arange(200))], report.overall, {})
    assert ranked.median_best_half_residual_m == ranked.median_reliable_half_residual_m
    assert np.isnan(EvalReport([], report.overall, {}).median_best_half_residual_m)


def test_errors_by_range_pools_frames_into_bands():
    from leader.errors import GeometryError
    from leader.eval.scene import errors_by_range

    # frame 1: 100 voxels by descending reliability, the reliable 50 at 5 m, the rest at 15 m;
    # frame 2: 100 voxels at 95 m (the open last band)
    errors = [np.arange(100.0), np.full(100, 7.0)]
    ranges = [np.r_[np.full(50, 5.0), np.full(50, 15.0)], np.full(100, 95.0)]
    bands = errors_by_range(errors, ranges, edges_m=(0.0, 10.0, 20.0, 80.0))
    assert [(b.lo_m, b.hi_m) for b in bands] == [(0, 10), (10, 20), (20, 80), (80, np.inf)]
    near, mid, empty, far = bands
    assert near.share == pytest.approx(1 / 4) and near.median_m == pytest.approx(24.5)
    assert near.reliable_share == 1.0 and near.reliable_median_m == pytest.approx(24.5)
    assert mid.median_m == pytest.approx(74.5) and mid.reliable_share == 0.0
    assert np.isnan(mid.reliable_median_m)
    assert empty.share == 0.0 and np.isnan(empty.median_m) and empty.reliable_share == 0.0
    assert far.share == pytest.approx(1 / 2) and far.median_m == 7.0
    assert far.reliable_share == pytest.approx(0.5)
    with pytest.raises(GeometryError, match="3 errors but 2 ranges"):
        errors_by_range([np.zeros(3)], [np.zeros(2)])
