"""The inference facade end to end: accuracy on a fitted scan, exact yaw equivariance of the
pose, checkpoint round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leader.checkpoint import load_checkpoint, save_checkpoint
from leader.errors import CheckpointError
from leader.geometry.se3 import make_pose, pose_error, rot_z
from leader.preprocess import PreprocessConfig
from leader.relocalizer import Relocalizer
from tests import scenes
from tests.fitting import overfit_tiny

BIN = 2 * math.pi / 1024
T_GT = make_pose(rot_z(0.7), [35.0, -12.0, 1.5])


def _scan(seed=3):
    # Columns turned by 0.37 of a column so that no ray lies exactly on an azimuth bin edge
    # (a point on an edge may fall on either side once rotated: voxelization is discontinuous).
    return scenes.scan(seed=seed, columns=1000, azimuth_offset=0.37 * 2 * math.pi / 1000,
                       max_range=50.0)


@pytest.fixture(scope="module")
def fitted():
    pre = PreprocessConfig(rectifier="none")
    scan = _scan()
    model, center, losses = overfit_tiny([scan], [T_GT], pre, steps=100, lr=1e-2)
    return Relocalizer(model, center, pre), scan, losses


def test_training_reduces_loss(fitted):
    _, _, losses = fitted
    assert np.mean(losses[-10:]) < 0.3 * np.mean(losses[:5])


def test_predict_recovers_the_fitted_pose(fitted):
    reloc, scan, _ = fitted
    pred = reloc.predict(scan)
    t_err, r_err = pose_error(pred.pose, T_GT)
    # A tiny net overfit for 100 steps: decimetre-level scene coordinates, so a loose bound.
    assert t_err < 1.0 and r_err < 3.0, (t_err, r_err)
    assert pred.pose.dtype == np.float64 and pred.scene_coords.dtype == np.float64
    m = pred.voxel_coords.shape[0]
    assert pred.scene_coords.shape == (m, 3) and pred.reliability.shape == (m,)
    assert len(pred.selected) == max(min(50, m), m // 2)
    assert {"preprocess", "network", "select", "solve", "total"} <= set(pred.timings_ms)


@pytest.mark.parametrize("multiple", [1, 17, 40])
def test_yaw_by_multiple_of_16_bins_rotates_pose_exactly(fitted, multiple):
    reloc, scan, _ = fitted
    theta = 16 * multiple * BIN
    R = rot_z(theta)
    turned = scan.copy()
    turned[:, :3] = scan[:, :3] @ R.T
    base, moved = reloc.predict(scan), reloc.predict(turned)
    expect = base.pose @ make_pose(R.T, np.zeros(3))
    # The solver iterates to a tolerance, so rounding differences end up around 1e-8.
    assert np.abs(moved.pose - expect).max() < 1e-6
    # Identical scene coordinates, on azimuth-shifted voxels.
    shifted = base.voxel_coords.copy()
    shifted[:, 0] = (shifted[:, 0] + 16 * multiple) % 1024
    order_b = np.lexsort(shifted.T[::-1])
    order_m = np.lexsort(moved.voxel_coords.T[::-1])
    assert np.array_equal(shifted[order_b], moved.voxel_coords[order_m])
    diff = np.abs(base.scene_coords[order_b] - moved.scene_coords[order_m]).max()
    # Identical up to float32 rounding of the network output (a GEMM row may round differently
    # depending on its position in the batch).
    ulp = np.spacing(np.float32(np.abs(base.scene_coords - reloc.scene_center).max()))
    assert diff <= 4 * ulp, (diff, ulp)


def test_checkpoint_round_trip(fitted, tmp_path):
    reloc, scan, _ = fitted
    path = tmp_path / "model.pt"
    save_checkpoint(path, reloc.model, reloc.preprocess, reloc.scene_center, {"note": "x"})
    ckpt = load_checkpoint(path)
    assert ckpt.extra == {"note": "x"} and ckpt.scene_center.dtype == np.float64
    again = Relocalizer.from_checkpoint(path)
    assert again.preprocess == reloc.preprocess
    np.testing.assert_array_equal(again.predict(scan).pose, reloc.predict(scan).pose)


def test_checkpoint_keeps_utm_centre_exact(fitted, tmp_path):
    reloc, _, _ = fitted
    center = np.array([619_937.123456, 5_735_712.654321, -110.25])
    save_checkpoint(tmp_path / "m.pt", reloc.model, reloc.preprocess, center)
    assert np.array_equal(load_checkpoint(tmp_path / "m.pt").scene_center, center)


def test_bad_checkpoint_raises(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"bad\.pt"):
        load_checkpoint(bad)
    with pytest.raises(CheckpointError, match="no such"):
        load_checkpoint(tmp_path / "missing.pt")


def test_yaw_study_exact_on_grid_and_measured_off_grid(fitted):
    from leader.eval.yaw import yaw_study

    reloc, scan, _ = fitted
    on_grid, quarter_turn, off_grid = yaw_study(reloc, scan, [5.625, 90.0, 1.0], T_GT)
    for row in (on_grid, quarter_turn):
        assert row.pose_translation_change_m < 1e-6 and row.pose_rotation_change_deg < 1e-4
        assert abs(row.residual_median_m - row.base_residual_median_m) < 1e-5
    # Off the 16-bin grid the voxels are re-gridded: the change is measured, finite, non-zero.
    assert np.isfinite(off_grid.residual_median_m) and off_grid.pose_translation_change_m > 0
