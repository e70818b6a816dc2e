"""The inference facade end to end: accuracy on a fitted scan, exact yaw equivariance of the
pose, checkpoint round trip."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from leader.checkpoint import load_checkpoint, save_checkpoint
from leader.errors import CheckpointError
from leader.geometry.se3 import make_pose, pose_error, rot_x, rot_y, rot_z
from leader.preprocess import PreprocessConfig
from leader.relocalizer import Relocalizer
from tests import scenes
from tests.fitting import overfit_tiny

BIN = 2 * math.pi / 1024
# The sensor is tilted (2 deg roll, -3 deg pitch), so ground rectification and pose
# compensation (eq. pose_comp) take part in every test below.
TILT = rot_y(np.deg2rad(-3.0)) @ rot_x(np.deg2rad(2.0))
T_GT = make_pose(rot_z(0.7), [35.0, -12.0, 1.5]) @ make_pose(TILT.T, np.zeros(3))


def _scan(seed=3):
    # Columns turned by 0.37 of a column so that no ray lies exactly on an azimuth bin edge
    # (a point on an edge may fall on either side once rotated: voxelization is discontinuous).
    level = scenes.scan(seed=seed, columns=1000, azimuth_offset=0.37 * 2 * math.pi / 1000,
                        max_range=50.0)
    level[:, :3] = level[:, :3] @ TILT.T
    return level


def _turned(scan, theta):
    out = scan.copy()
    out[:, :3] = scan[:, :3] @ rot_z(theta).T
    return out


@pytest.fixture(scope="module")
def fitted():
    pre = PreprocessConfig()  # Patchwork++ rectification and phase alignment
    scan = _scan()
    model, center, losses = overfit_tiny([scan], [T_GT], pre, steps=100, lr=1e-2)
    return Relocalizer(model, center, pre), scan, losses


def test_training_reduces_loss(fitted):
    _, _, losses = fitted
    assert np.mean(losses[-10:]) < 0.3 * np.mean(losses[:5])


def residual_tilt_deg(pred, yaw: float = 0.0) -> float:
    """Angle between the rectified frame's z axis and the level sensor's, for a scan turned by
    `yaw` (its points are rot_z(yaw) TILT level)."""
    cos = (pred.T_plane[:3, :3] @ rot_z(yaw) @ TILT)[2, 2]
    return float(np.degrees(np.arccos(np.clip(cos, -1, 1))))


def test_predict_recovers_the_fitted_pose(fitted):
    reloc, scan, _ = fitted
    pred = reloc.predict(scan)
    assert pred.rectified
    # Patchwork++ undoes the 3.6 deg tilt: measured residual 0.003 deg.
    assert residual_tilt_deg(pred) < 0.2
    t_err, r_err = pose_error(pred.pose, T_GT)
    # A tiny net overfit for 100 steps (warm-up + cosine): measured 0.017 m / 0.06 deg; the
    # bounds leave room for other BLAS builds, far below the metres of a wrong fit.
    assert t_err < 0.2 and r_err < 0.5, (t_err, r_err)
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
    base, moved = reloc.predict(scan), reloc.predict(_turned(scan, theta))
    # Default rectifier on the tilted scan: both predictions are rectified (a turn keeps the
    # tilt magnitude), so rectification and pose compensation are inside the exact check.
    assert base.rectified and moved.rectified
    assert residual_tilt_deg(base) < 0.2 and residual_tilt_deg(moved, theta) < 0.2  # measured 0.003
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


@pytest.mark.parametrize("angle_deg", [1.0, 2.8125, 33.3, 187.77, -0.01])
def test_any_yaw_rotates_pose_exactly_with_phase_alignment(fitted, angle_deg):
    """Off the 16-bin grid too: alignment turns every yaw into a whole number of grid steps."""
    reloc, scan, _ = fitted
    theta = math.radians(angle_deg)
    base, moved = reloc.predict(scan), reloc.predict(_turned(scan, theta))
    assert base.rectified and moved.rectified
    dt, dr = pose_error(moved.pose, base.pose @ make_pose(rot_z(-theta), np.zeros(3)))
    assert dt < 1e-6 and dr < 1e-5, (dt, dr)


def test_without_phase_alignment_off_grid_turns_move_the_pose(fitted):
    """Control: the same model on unaligned voxels; a 2.8125 deg turn re-grids them, and the
    pose of the 100-step fit moves (measured 0.098 m / 0.61 deg; 0.04 m at 1 deg, 0.12 m at
    33.3 deg), i.e. the exact test above is not met by accident. The upper bound says the
    moved pose is still a fit of the scan (decimetres), not a solver failure."""
    reloc, scan, _ = fitted
    plain = Relocalizer(reloc.model, reloc.scene_center,
                        replace(reloc.preprocess, phase_align=False))
    theta = math.radians(2.8125)
    base, moved = plain.predict(scan), plain.predict(_turned(scan, theta))
    dt, _ = pose_error(moved.pose, base.pose @ make_pose(rot_z(-theta), np.zeros(3)))
    assert 0.01 < dt < 1.0, dt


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


def test_yaw_study_exact_on_and_off_grid(fitted):
    from leader.eval.yaw import yaw_study

    reloc, scan, _ = fitted
    rows = yaw_study(reloc, scan, [5.625, 90.0, 1.0, 33.3], T_GT)
    for row in rows:
        assert row.pose_translation_change_m < 1e-6 and row.pose_rotation_change_deg < 1e-4
        assert abs(row.residual_median_m - row.base_residual_median_m) < 1e-5
        assert row.residual_median_m < 0.5  # the fitted scan: decimetres


def test_yaw_study_residuals_are_against_the_reference_pose(fitted):
    from dataclasses import FrozenInstanceError

    from leader.eval.yaw import yaw_study

    reloc, scan, _ = fitted
    # a ground truth 3 m beside the true pose: every residual is ~3 m, not the fit's decimetres
    moved_gt = make_pose(np.eye(3), [0.0, 3.0, 0.0]) @ T_GT
    far = yaw_study(reloc, scan, [90.0], moved_gt)[0]
    assert 2.5 < far.base_residual_median_m < 3.5 and 2.5 < far.residual_median_m < 3.5
    # no ground truth: residuals against the un-turned prediction itself
    own = yaw_study(reloc, scan, [90.0])[0]
    assert own.base_residual_median_m < far.base_residual_median_m - 2.0
    with pytest.raises(FrozenInstanceError):
        own.angle_deg = 1.0  # type: ignore[misc]
