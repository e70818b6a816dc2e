"""Euler conventions of the NCLT groundtruth CSV and the Oxford INS CSV, against references that
share no code with leader: SciPy's Rotation (extrinsic "xyz" = Rz(yaw) Ry(pitch) Rx(roll)),
matrices multiplied out by hand, and rows of a real SGLoc file (the committed excerpt)."""

from __future__ import annotations

import csv
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from leader.data.formats import base, nclt, oxford
from leader.geometry import se3

# Gimbal lock (pitch = +-pi/2 exactly, and within 1e-6 of it where arcsin loses digits), plus
# random angles over the whole range.
LOCK_PITCHES = [np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-6, -np.pi / 2 + 1e-9]


def scipy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()


def random_angles(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    angles = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi / 2, np.pi / 2, n),
                              rng.uniform(-np.pi, np.pi, n)])
    lock = [[0.3, p, -2.5] for p in LOCK_PITCHES]
    return np.concatenate([angles, lock])


def write_nclt_csv(path: Path, rows: list[list[float]]) -> None:
    with open(path, "w", newline="") as handle:
        csv.writer(handle).writerows([[1_326_030_975_000_000 + 10_000 * i, *map(repr, r)]
                                      for i, r in enumerate(rows)])


def test_hand_multiplied_matrices_fix_the_order():
    # Rz(pi/2) Rx(pi/2) by hand: [[0,-1,0],[1,0,0],[0,0,1]] @ [[1,0,0],[0,0,-1],[0,1,0]]
    # = [[0,0,1],[1,0,0],[0,1,0]]; the intrinsic order Rx Rz would give [[0,-1,0],[0,0,-1],[1,0,0]].
    expected = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(se3.euler_to_matrix(np.pi / 2, 0.0, np.pi / 2), expected,
                               atol=1e-15)
    np.testing.assert_allclose(scipy_matrix(np.pi / 2, 0.0, np.pi / 2), expected, atol=1e-15)
    # Ry(pi/2) alone maps x to -z: [[0,0,1],[0,1,0],[-1,0,0]]
    np.testing.assert_allclose(se3.euler_to_matrix(0.0, np.pi / 2, 0.0),
                               [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-15)


def test_matrices_equal_scipy_extrinsic_xyz():
    angles = random_angles(200, seed=0)
    batch = base.euler_to_matrix_batch(angles[:, 0], angles[:, 1], angles[:, 2])
    ref = Rotation.from_euler("xyz", angles).as_matrix()
    assert np.abs(batch - ref).max() < 1e-15 * 4  # a few ulp: measured max 4.4e-16
    for (r, p, y), R in zip(angles, ref, strict=True):  # per matrix, measured max 4.4e-16
        assert np.abs(se3.euler_to_matrix(r, p, y) - R).max() < 1e-15


@pytest.mark.filterwarnings("ignore:Gimbal lock detected")
def test_angles_from_matrices_reproduce_them_including_gimbal_lock():
    angles = random_angles(200, seed=1)
    T = np.tile(np.eye(4), (len(angles), 1, 1))
    T[:, :3, :3] = Rotation.from_euler("xyz", angles).as_matrix()
    rows = base.xyzrpy_from_poses(T)
    # Reproduction to rounding, also within 1e-6 of the lock (arcsin there used to lose 3e-7).
    got = Rotation.from_euler("xyz", rows[:, 3:]).as_matrix()
    assert np.abs(got - T[:, :3, :3]).max() < 1e-15  # measured 5.0e-16
    for T_44, row in zip(T, rows, strict=True):
        np.testing.assert_allclose(se3.xyzrpy_from_pose(T_44), row, rtol=0, atol=1e-15)
    # Away from the lock the angles are SciPy's (pitch in [-pi/2, pi/2], same branch).
    free = np.abs(np.abs(angles[:, 1]) - np.pi / 2) > 1e-3
    ref = Rotation.from_matrix(T[free, :3, :3]).as_euler("xyz")
    wrapped = np.angle(np.exp(1j * (rows[free, 3:] - ref)))
    assert np.abs(wrapped).max() < 1e-12  # measured max 8.9e-15 (angle unwrapping)
    # At exact lock roll is set to 0 and the coupled angle goes into yaw.
    assert np.all(rows[-4:-2, 3] == 0.0)


def test_nclt_csv_reader_equals_scipy(tmp_path):
    angles = random_angles(50, seed=2)
    xyz = np.random.default_rng(3).normal(0, 300, (len(angles), 3))
    path = tmp_path / "groundtruth_2012-01-22.csv"
    write_nclt_csv(path, np.column_stack([xyz, angles]).tolist())  # roll, pitch, heading
    gt = nclt.read_groundtruth_csv(path)
    assert np.abs(gt.poses[:, :3, :3] - Rotation.from_euler("xyz", angles).as_matrix()).max() \
        < 1e-15
    np.testing.assert_array_equal(gt.poses[:, :3, 3], xyz)


def test_oxford_ins_reader_equals_scipy(tmp_path):
    angles = random_angles(30, seed=4)
    path = tmp_path / "ins.csv"
    lines = [",".join(oxford.INS_COLUMNS)]
    for i, (r, p, y) in enumerate(angles.tolist()):
        lines.append(f"{1_547_215_350_000_000 + 20_000 * i},INS_SOLUTION_GOOD,51.7,-1.2,110.0,"
                     f"5735700.25,620014.5,-110.5,30U,0,0,0,{r!r},{p!r},{y!r}")
    path.write_text("\n".join(lines) + "\n")
    ins = oxford.read_ins_csv(path)
    assert np.abs(ins.poses[:, :3, :3] - Rotation.from_euler("xyz", angles).as_matrix()).max() \
        < 1e-15
    np.testing.assert_array_equal(ins.poses[0, :3, 3], [5735700.25, 620014.5, -110.5])


# The first two rows of fixtures/sgloc/NCLT/2012-01-22/velodyne_left_False.h5 (real SGLoc data)
# and the angles computed from them by hand with roll = atan2(R21, R22), pitch = -asin(R20),
# yaw = atan2(R10, R00); row 0: R20 = -0.011494232261873193, R21 = -0.01680059402865489,
# R22 = 0.9997927898644771, R10 = -0.2990415175274655, R00 = 0.9541708722338891 gives
# roll = -0.016802494576757, pitch = 0.011494485374888, yaw = -0.30370875360984106.
NCLT_FIXTURE = "NCLT/2012-01-22/velodyne_left_False.h5"
NCLT_HAND_ROWS = [
    (75.45279056220075, 108.02569174271581, -3.298800547414632,
     -0.016802494576757, 0.011494485374888, -0.30370875360984106),
    (75.45279056220075, 108.02569174271581, -3.298800547414632,
     -0.016754420601938, 0.010285175496001, -0.30364219684821403),
]
# Same for the first two rows of the Oxford excerpt (absolute UTM, yaw ~70 deg).
OXFORD_FIXTURE = "QEOxford/2019-01-11-14-02-26-radar-oxford-10k/velodyne_left_False.h5"
OXFORD_HAND_ROWS = [
    (5736084.52314649, 619948.3872691353, -109.8760352427123,
     -0.12156437793103718, 0.013427891016366518, 1.2230503997832811),
    (5736084.523657877, 619948.3869148099, -109.87594821097603,
     -0.12156402294560031, 0.013425719512863046, 1.2230550501629178),
]


def stored_rows(path: Path, n: int) -> np.ndarray:
    """The first n rows as 3x4 [R | t], read with plain h5py."""
    with h5py.File(path, "r") as handle:
        return handle["poses"][:n].reshape(n, 3, 4)


def test_hand_computed_nclt_rows_of_a_real_file(tmp_path, fixtures_dir):
    stored = stored_rows(fixtures_dir / "sgloc" / NCLT_FIXTURE, 2)
    path = tmp_path / "groundtruth_2012-01-22.csv"
    write_nclt_csv(path, [list(r) for r in NCLT_HAND_ROWS])
    poses = nclt.read_groundtruth_csv(path).poses
    # 1e-14: the hand angles carry 15-17 digits; measured 1.1e-16
    assert np.abs(poses[:, :3, :] - stored).max() < 1e-14


def test_hand_computed_oxford_rows_of_a_real_file(tmp_path, fixtures_dir):
    stored = stored_rows(fixtures_dir / "sgloc" / OXFORD_FIXTURE, 2)
    lines = [",".join(oxford.INS_COLUMNS)]
    for i, (n, e, d, r, p, y) in enumerate(OXFORD_HAND_ROWS):
        lines.append(f"{1_547_215_350_181_028 + i},G,0,0,0,{n!r},{e!r},{d!r},30U,0,0,0,"
                     f"{r!r},{p!r},{y!r}")
    path = tmp_path / "ins.csv"
    path.write_text("\n".join(lines) + "\n")
    poses = oxford.read_ins_csv(path).poses
    assert np.abs(poses[:, :3, :3] - stored[:, :, :3]).max() < 1e-14  # as above
    np.testing.assert_array_equal(poses[:, :3, 3], stored[:, :, 3])
