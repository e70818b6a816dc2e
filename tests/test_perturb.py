"""Test-time perturbations (leader.eval.perturb): what each keeps, moves and reproduces."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from leader.data.sequence import Frame
from leader.errors import ConfigError, GeometryError
from leader.eval.perturb import (
    PERTURBATIONS,
    FramePerturbation,
    crop_fov,
    drop_points,
    gaussian_noise,
    get_perturbation,
    random_dropout,
    random_tilt,
    tilt,
    turn_yaw,
    yaw_perturbation,
)
from leader.geometry.se3 import transform


def _scan(n: int = 2000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-30, 30, (n, 3)), rng.uniform(0, 255, n)])


def _ground(n: int = 500) -> np.ndarray:
    rng = np.random.default_rng(1)
    xy = rng.uniform(-20, 20, (n, 2))
    return np.column_stack([xy, np.full(n, -1.5), np.zeros(n)])


def _normal(points_n3: np.ndarray) -> np.ndarray:
    centred = points_n3 - points_n3.mean(axis=0)
    normal = np.linalg.svd(centred)[2][-1]
    return normal * np.sign(normal[2])


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5])
def test_dropout_keeps_the_expected_fraction(fraction):
    scan = _scan()
    out, A = drop_points(scan, fraction, np.random.default_rng(3))
    assert len(out) == len(scan) - round(fraction * len(scan))
    assert np.array_equal(A, np.eye(4))
    rows = {tuple(r) for r in scan}
    assert all(tuple(r) in rows for r in out)  # a subset, nothing moved


def test_random_dropout_fraction_lies_in_range():
    scan = _scan()
    kept = [len(random_dropout(scan, np.random.default_rng(s))[0]) / len(scan)
            for s in range(50)]
    assert min(kept) >= 0.5 and max(kept) <= 0.9
    assert max(kept) - min(kept) > 0.2  # the fraction is drawn, not fixed


def test_fov_crop_keeps_only_the_front_half_space():
    scan = _scan()
    out, _ = crop_fov(scan, 180.0)
    assert (out[:, 0] >= 0).all()
    assert len(out) == int((scan[:, 0] >= 0).sum())
    narrow, _ = crop_fov(scan, 90.0)
    assert (np.abs(np.arctan2(narrow[:, 1], narrow[:, 0])) <= np.pi / 4).all()
    with pytest.raises(ConfigError):
        crop_fov(scan, 0.0)


@pytest.mark.parametrize(("pitch", "roll"), [(10.0, 0.0), (0.0, -10.0), (-7.0, 0.0)])
def test_tilt_turns_the_ground_normal_by_the_tilt(pitch, roll):
    ground = _ground()
    out, A = tilt(ground, np.deg2rad(pitch), np.deg2rad(roll))
    angle = np.rad2deg(np.arccos(np.clip(_normal(out[:, :3]) @ [0, 0, 1], -1, 1)))
    assert angle == pytest.approx(abs(pitch) + abs(roll), abs=1e-9)
    np.testing.assert_allclose(transform(A, ground[:, :3]), out[:, :3], atol=1e-12)
    assert out.dtype == np.float64


def test_random_tilt_stays_within_ten_degrees():
    ground = _ground()
    angles = []
    for s in range(30):
        out, _ = random_tilt(ground, np.random.default_rng(s))
        angles.append(np.rad2deg(np.arccos(_normal(out[:, :3]) @ [0, 0, 1])))
    assert max(angles) <= np.hypot(10, 10) + 1e-9 and max(angles) > 3.0


def test_gaussian_noise_has_the_requested_sigma():
    scan = _scan(20000)
    out, _ = gaussian_noise(scan, np.random.default_rng(0), 0.05)
    diff = out[:, :3] - scan[:, :3]
    assert np.std(diff) == pytest.approx(0.05, rel=0.02)
    assert np.array_equal(out[:, 3], scan[:, 3])


def test_yaw_turn_keeps_ranges_and_heights():
    scan = _scan()
    out, A = turn_yaw(scan, np.pi)
    np.testing.assert_allclose(out[:, :2], -scan[:, :2], atol=1e-12)
    np.testing.assert_array_equal(out[:, 2], scan[:, 2])
    np.testing.assert_allclose(A[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)


@pytest.mark.parametrize("name", sorted(PERTURBATIONS))
def test_perturbations_are_reproducible_and_float64(name):
    scan = _scan(500).astype(np.float32)
    frame = Frame("seq", 1234, np.eye(4), "unused")
    pert = FramePerturbation(get_perturbation(name), seed=5)
    a, b = pert(scan, frame), pert(scan, frame)
    assert a.dtype == np.float64 and np.array_equal(a, b)
    other = FramePerturbation(get_perturbation(name), seed=6)(scan, frame)
    if name in ("random_yaw", "dropout", "noise", "pitch_roll"):
        assert a.shape != other.shape or not np.array_equal(a, other)


@pytest.mark.parametrize("name", ["random_yaw", "pitch_roll", "yaw180"])
def test_frame_ground_truth_follows_the_moved_scan(name):
    """World points are unchanged: T_gt p == T_pert (A p) for every point."""
    scan = _scan(300)
    rng = np.random.default_rng(9)
    T_gt = np.eye(4)
    T_gt[:3, 3] = rng.normal(0, 100, 3)
    frame = Frame("seq", 77, T_gt, "unused")
    pert = FramePerturbation(get_perturbation(name), seed=2)
    moved = pert(scan, frame)
    np.testing.assert_allclose(transform(pert.frame(frame).pose_44, moved[:, :3]),
                               transform(T_gt, scan[:, :3]), atol=1e-9)


def test_fixed_yaw_rows_and_unknown_names():
    assert yaw_perturbation(90).label == "Yaw +90 deg"
    with pytest.raises(ConfigError, match="perturbation"):
        get_perturbation("bogus")


# --- the boundaries and defaults each function documents (found by tools/mutation.py) ---


def test_scans_of_another_shape_are_one_clear_error():
    for bad in (np.zeros((10, 3)), np.zeros(4), np.zeros((2, 4, 1))):
        with pytest.raises(GeometryError, match=r"expected shape \(N, 4\)"):
            crop_fov(bad)


def test_random_tilt_draws_pitch_and_roll_each_up_to_ten_degrees():
    pitch, roll = [], []
    for s in range(200):
        A = random_tilt(_ground(3), np.random.default_rng(s))[1]
        # A = R_y(pitch) R_x(roll): A[2, 0] = -sin(pitch), A[1, 1:] = (cos(roll), -sin(roll))
        pitch.append(np.rad2deg(-np.arcsin(A[2, 0])))
        roll.append(np.rad2deg(np.arctan2(-A[1, 2], A[1, 1])))
    for angles in (np.abs(pitch), np.abs(roll)):
        assert angles.max() <= 10.0 and angles.max() > 9.5  # uniform over [-10, 10]


def test_fov_crop_bounds_and_its_edge():
    scan = _scan()
    out, A = crop_fov(scan)  # the default is Table 5's 180 deg
    assert len(out) == int((scan[:, 0] >= 0).sum())
    assert np.array_equal(A, np.eye(4))
    assert len(crop_fov(scan, 360.0)[0]) == len(scan)
    ahead = np.array([[10.0, 0.0, 0.0, 1.0], [10.0, 0.04, 0.0, 1.0], [10.0, 0.1, 0.0, 1.0]])
    np.testing.assert_array_equal(crop_fov(ahead, 0.5)[0], ahead[:2])  # 0.23 deg kept, 0.57 not
    for bad in (-1.0, 360.5, 400.0):
        with pytest.raises(ConfigError, match="fov_deg"):
            crop_fov(scan, bad)
    # points exactly on the y axis lie on the 180 deg edge: kept (x >= 0)
    edge = np.array([[0.0, 5.0, 1.0, 7.0], [0.0, -3.0, 0.0, 1.0], [-1e-9, 2.0, 0.0, 1.0]])
    np.testing.assert_array_equal(crop_fov(edge, 180.0)[0], edge[:2])


def test_dropout_fraction_bounds():
    scan = _scan(100)
    out, A = drop_points(scan, 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(out, scan)
    assert np.array_equal(A, np.eye(4))
    for bad in (-0.1, 1.0, 1.5):
        with pytest.raises(ConfigError, match="fraction"):
            drop_points(scan, bad, np.random.default_rng(0))


def test_gaussian_noise_default_zero_mean_and_bounds():
    scan = _scan(20000)
    out, A = gaussian_noise(scan, np.random.default_rng(1))  # the default is Table 5's 0.05 m
    diff = out[:, :3] - scan[:, :3]
    assert np.std(diff) == pytest.approx(0.05, rel=0.02)
    # mean 0: the standard error of 20,000 draws is 0.00035 m; measured 0.0007 m (2 of them)
    assert np.abs(diff.mean(axis=0)).max() < 0.0015
    assert np.array_equal(A, np.eye(4))
    np.testing.assert_array_equal(gaussian_noise(scan, np.random.default_rng(1), 0.0)[0], scan)
    for bad in (-0.01, float("nan")):
        with pytest.raises(ConfigError, match="sigma_m"):
            gaussian_noise(scan, np.random.default_rng(1), bad)


def test_registered_perturbations_do_what_their_rows_say():
    scan, rng = _scan(), np.random.default_rng(0)
    out, A = PERTURBATIONS["none"].fn(scan, rng)
    np.testing.assert_array_equal(out, scan)
    assert np.array_equal(A, np.eye(4))
    A = PERTURBATIONS["yaw180"].fn(scan, rng)[1]
    np.testing.assert_allclose(A[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    out = PERTURBATIONS["fov180"].fn(scan, rng)[0]
    assert len(out) == int((scan[:, 0] >= 0).sum())
    A = yaw_perturbation(90).fn(scan, rng)[1]
    np.testing.assert_allclose(A[:2, :2], [[0.0, -1.0], [1.0, 0.0]], atol=1e-15)


def test_perturbation_records_are_frozen():
    pert = FramePerturbation(get_perturbation("random_yaw"))
    assert pert.seed == 0  # the documented default
    with pytest.raises(dataclasses.FrozenInstanceError):
        pert.seed = 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        pert.perturbation.name = "other"


def test_each_frame_gets_its_own_draw():
    """Frames are keyed by their full timestamp: NCLT's microsecond stamps, 126 us apart or a
    second apart, draw different yaws; the same stamp, the same yaw."""
    pert = FramePerturbation(get_perturbation("random_yaw"), seed=3)
    stamps = [1326030975726043, 1326030975726043 + 126, 1326030976726043]
    yaws = [pert.frame(Frame("seq", t, np.eye(4), "unused")).pose_44[0, 1] for t in stamps]
    assert len(set(yaws)) == len(yaws)
    again = pert.frame(Frame("seq", stamps[0], np.eye(4), "unused")).pose_44[0, 1]
    assert again == yaws[0]
