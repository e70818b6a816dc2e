"""SGLoc / QEOxford ground-truth h5 files, split files and pose stats (checked with h5py and
plain text parsing, not with the readers under test)."""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest

from leader.data.formats import base, ground_truth_h5, pose_stats, splits
from leader.errors import FormatError
from leader.geometry import se3


def utm_poses(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    poses = np.stack([se3.random_pose(rng, 300.0) for _ in range(n)])
    poses[:, :3, 3] += [5_735_700.0, 620_000.0, -110.0]
    ts = 1_547_215_350_181_028 + np.cumsum(rng.integers(40_000, 60_000, n))
    return ts, poses


def raw_datasets(path):
    with h5py.File(path, "r") as handle:
        return handle["poses"][()], handle["valid_timestamps"][()]


def test_sgloc_round_trip_float64_row_major_3x4(tmp_path):
    ts, poses = utm_poses(60)
    path = tmp_path / "velodyne_left_False.h5"
    ground_truth_h5.write_sgloc_h5(path, ts, poses)
    rows, stored_ts = raw_datasets(path)
    assert rows.dtype == np.float64 and rows.shape == (60, 12) and stored_ts.dtype == np.int64
    np.testing.assert_array_equal(rows[:, [3, 7, 11]], poses[:, :3, 3])
    np.testing.assert_array_equal(rows.reshape(-1, 3, 4)[:, :, :3], poses[:, :3, :3])
    got_ts, got = ground_truth_h5.read_sgloc_h5(path)
    assert got_ts.dtype == np.int64 and got.dtype == np.float64
    np.testing.assert_array_equal(got_ts, ts)
    assert np.abs(got - poses).max() < 1e-12 * 1e7  # 1e-12 relative at UTM magnitude
    assert np.abs(got[:, :3, :3] - poses[:, :3, :3]).max() < 1e-12
    np.testing.assert_array_equal(got[:, :3, 3], poses[:, :3, 3])
    assert base.rotation_errors(got[:, :3, :3]).max() < 1e-9


def test_qeoxford_round_trip_float32_r9_t3(tmp_path):
    ts, poses = utm_poses(60, seed=1)
    path = tmp_path / "velodyne_left_calibrateFalse.h5"
    ground_truth_h5.write_qeoxford_h5(path, ts, poses)
    rows, _ = raw_datasets(path)
    assert rows.dtype == np.float32
    np.testing.assert_array_equal(rows[:, 9:], poses[:, :3, 3].astype(np.float32))
    np.testing.assert_array_equal(rows[:, :9], poses[:, :3, :3].reshape(-1, 9).astype(np.float32))
    assert np.all(rows[:, 9].astype(np.float64) % 0.5 == 0)  # float32 northing: 0.5 m steps
    got_ts, got = ground_truth_h5.read_qeoxford_h5(path)
    np.testing.assert_array_equal(got_ts, ts)
    np.testing.assert_array_equal(got[:, :3, 3], rows[:, 9:].astype(np.float64))
    assert np.abs(got[:, :3, :3] - poses[:, :3, :3]).max() < 1e-6  # float32 precision
    assert np.abs(got[:, :3, 3] - poses[:, :3, 3]).max() <= 0.25  # half a 0.5 m step
    assert base.rotation_errors(got[:, :3, :3]).max() < 1e-9  # re-orthonormalised in float64
    _, exact = ground_truth_h5.read_qeoxford_h5(path, orthonormalize=False)
    np.testing.assert_array_equal(exact[:, :3, :3].reshape(-1, 9), rows[:, :9])


def write_raw(path, poses=None, ts=None, **extra):
    with h5py.File(path, "w") as handle:
        if poses is not None:
            handle["poses"] = poses
        if ts is not None:
            handle["valid_timestamps"] = ts
        for name, value in extra.items():
            handle[name] = value


def good_rows(n: int = 5) -> tuple[np.ndarray, np.ndarray]:
    ts, poses = utm_poses(n, seed=2)
    return ground_truth_h5.poses_to_rows(poses, "sgloc"), ts


BAD_H5 = {
    "no poses": (lambda r, t: (None, t), r"dataset 'poses': expected present"),
    "no timestamps": (lambda r, t: (r, None), r"dataset 'valid_timestamps': expected present"),
    "11 columns": (lambda r, t: (r[:, :11], t), r"dataset 'poses': expected float \(N, 12\) rows"),
    "3x4 array": (lambda r, t: (r.reshape(5, 3, 4), t), r"dataset 'poses': expected float \(N, 12"),
    "short ts": (lambda r, t: (r, t[:4]), r"dataset 'valid_timestamps': expected integer \(5,\)"),
    "float ts": (lambda r, t: (r, t * 1.0), r"dataset 'valid_timestamps': expected integer"),
    "swapped ts": (lambda r, t: (r, t[[0, 2, 1, 3, 4]]),
                   r"dataset 'valid_timestamps': expected strictly increasing timestamps, "
                   r"got \d+ then \d+ at index 2"),
    "repeated ts": (lambda r, t: (r, np.array([1, 2, 2, 3, 4])),
                    r"dataset 'valid_timestamps': expected strictly increasing timestamps, "
                    r"got 2 then 2"),
    "scaled R": (lambda r, t: (r * np.r_[1.0, 1.1, np.ones(10)], t),
                 r"dataset 'poses' \(sgloc layout\): expected orthonormal rotations"),
    "NaN": (lambda r, t: (np.where(np.arange(12) == 5, np.nan, r), t),
            r"dataset 'poses': expected finite values"),
}


@pytest.mark.parametrize(("mutate", "message"), BAD_H5.values(), ids=BAD_H5.keys())
def test_bad_h5_files_name_file_and_dataset(tmp_path, mutate, message):
    rows, ts = mutate(*good_rows())
    path = tmp_path / "velodyne_left_False.h5"
    write_raw(path, rows, ts)
    with pytest.raises(FormatError, match=r"velodyne_left_False\.h5: " + message):
        ground_truth_h5.read_sgloc_h5(path)


def test_layouts_are_not_interchangeable(tmp_path):
    ts, poses = utm_poses(5, seed=3)
    path = tmp_path / "velodyne_left_False.h5"
    ground_truth_h5.write_sgloc_h5(path, ts, poses)
    with pytest.raises(FormatError, match=r"\(qeoxford layout\): expected orthonormal"):
        ground_truth_h5.read_qeoxford_h5(path)
    (tmp_path / "junk.h5").write_bytes(b"junk")
    with pytest.raises(FormatError, match=r"junk\.h5: file: expected a readable HDF5"):
        ground_truth_h5.read_sgloc_h5(tmp_path / "junk.h5")


def test_writer_validates_and_leaves_nothing_behind(tmp_path):
    ts, poses = utm_poses(4, seed=4)
    path = tmp_path / "gt.h5"
    bad = poses.copy()
    bad[2, :3, :3] *= 1.01
    with pytest.raises(FormatError, match=r"gt\.h5: poses: expected orthonormal"):
        ground_truth_h5.write_sgloc_h5(path, ts, bad)
    with pytest.raises(FormatError, match=r"gt\.h5: timestamps: expected strictly increasing"):
        ground_truth_h5.write_sgloc_h5(path, ts[::-1], poses)
    with pytest.raises(FormatError, match=r"gt\.h5: timestamps: expected 4 timestamps"):
        ground_truth_h5.write_sgloc_h5(path, ts[:3], poses)
    assert list(tmp_path.iterdir()) == []


# --- split files ---------------------------------------------------------------------------------


def test_split_file_comments_and_missing_final_newline(tmp_path):
    path = tmp_path / "valid_split.txt"
    path.write_text("#2012-02-12\n#2012-02-19\n2012-03-31\n\n  # 2012-05-26  \n2012-05-27")
    assert splits.read_split(path) == ["2012-03-31", "2012-05-27"]
    assert splits.read_split_all(path) == (["2012-03-31", "2012-05-27"],
                                           ["2012-02-12", "2012-02-19", "2012-05-26"])


def test_split_round_trip_and_errors(tmp_path):
    path = tmp_path / "train_split.txt"
    splits.write_split(path, ["a", "b", "c"], commented_out={"b"})
    assert path.read_text() == "a\n#b\nc\n"
    assert splits.read_split(path) == ["a", "c"]
    path.write_text("a\nb c\n")
    with pytest.raises(FormatError, match=r"train_split\.txt: line 2: expected one sequence"):
        splits.read_split(path)
    path.write_text("a\n#a\n")
    with pytest.raises(FormatError, match=r"train_split\.txt: sequences: expected each name once"):
        splits.read_split(path)
    with pytest.raises(FormatError, match="commented_out"):
        splits.write_split(path, ["a"], commented_out={"z"})


# --- pose stats ----------------------------------------------------------------------------------


def test_pose_stats_compute_write_read(tmp_path):
    (_, a), (_, b) = utm_poses(30, seed=5), utm_poses(20, seed=6)
    stats = pose_stats.compute_pose_stats([a, b])
    t = np.concatenate([a[:, :3, 3], b[:, :3, 3]])
    np.testing.assert_allclose(stats.mean, t.sum(axis=0) / 50, rtol=1e-15)
    np.testing.assert_allclose(stats.std, np.sqrt(((t - t.mean(0)) ** 2).sum(0) / 50), rtol=1e-12)
    path = tmp_path / "pose_stats.txt"
    pose_stats.write_pose_stats(path, stats)
    np.testing.assert_array_equal(np.loadtxt(path), np.stack(stats))
    back = pose_stats.read_pose_stats(path)
    np.testing.assert_array_equal(back.mean, stats.mean)
    np.testing.assert_array_equal(back.std, stats.std)


def test_pose_stats_reads_the_published_style_and_rejects_bad_files(tmp_path):
    path = tmp_path / "NCLT_pose_stats.txt"
    path.write_text("-104.2464047 -381.2804443 8.2290920\n118.8724964 193.5478438 4.8854634\n")
    stats = pose_stats.read_pose_stats(path)
    assert stats.mean.tolist() == [-104.2464047, -381.2804443, 8.2290920]
    path.write_text("1 2 3\n")
    with pytest.raises(FormatError, match=r"NCLT_pose_stats\.txt: rows: expected two rows"):
        pose_stats.read_pose_stats(path)
    path.write_text("1 2 3\n1 -2 3\n")
    with pytest.raises(FormatError, match=r"row 2 \(std\): expected non-negative"):
        pose_stats.read_pose_stats(path)


@pytest.mark.parametrize("layout", ["sgloc", "qeoxford"])
def test_readers_return_proper_rotations_by_default(tmp_path, layout):
    # A stored rotation a few 1e-6 off orthonormal (float32 storage leaves ~2e-7): inside the
    # tolerance, and projected onto SO(3) unless the caller asks for the stored values.
    ts, poses = utm_poses(3, seed=9)
    path = tmp_path / f"{layout}.h5"
    ground_truth_h5.write_pose_h5(path, ts, poses, layout)
    with h5py.File(path, "r+") as handle:
        rows = handle["poses"][()]
        rows[1, 0] *= 1 + 4e-6  # R[0, 0] in both layouts
        handle["poses"][...] = rows
    read = {"sgloc": ground_truth_h5.read_sgloc_h5, "qeoxford": ground_truth_h5.read_qeoxford_h5}
    _, got = read[layout](path)
    assert base.rotation_errors(got[:, :3, :3]).max() < 1e-12
    _, stored = read[layout](path, orthonormalize=False)
    assert base.rotation_errors(stored[1:2, :3, :3])[0] > 1e-6
    _, default = ground_truth_h5.read_pose_h5(path, layout)
    np.testing.assert_array_equal(default, got)


def test_pose_layouts_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        ground_truth_h5.LAYOUTS["sgloc"].dtype = "<f4"
