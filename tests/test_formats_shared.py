"""The loaders on the real SGLoc ground-truth files (LEADER_SHARED_DATA; skipped otherwise).

The shared release ships only some sequences (:data:`SHIPPED`). Each of them must be there: a
missing file fails the test. Checks that need more (the exact pose-stats reproduction needs all
four training sequences) skip with the reason; see tests/README.md for what runs.
"""

from __future__ import annotations

import csv
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from leader.data.formats import base, nclt, oxford, pose_stats, splits
from leader.data.specs import load_spec

pytestmark = pytest.mark.shared_data

DATASETS = {"nclt": ("NCLT", 0.2), "oxford": ("QEOxford", 0.05), "qeoxford": ("QEOxford", 0.05)}
#: The sequences of the shared ground-truth release (both Oxford files exist for each).
SHIPPED = {
    "nclt": ("2012-01-22", "2012-02-02", "2012-02-12", "2012-02-19"),
    "oxford": ("2019-01-11-14-02-26", "2019-01-15-13-06-37"),
    "qeoxford": ("2019-01-11-14-02-26", "2019-01-15-13-06-37"),
}
FIXTURES = Path(__file__).resolve().parent.parent / "fixtures" / "sgloc"


def sequences_to_load(name: str, root: Path) -> list[str]:
    """The shipped sequences (each must exist) and any other sequence of the spec found."""
    spec = load_spec(name)
    missing = [s for s in SHIPPED[name] if not spec.ground_truth_path(root, s).is_file()]
    assert not missing, f"{name}: shipped sequences missing under {root}: {missing}"
    extra = [s for s in spec.sequences if s not in SHIPPED[name]
             and spec.ground_truth_path(root, s).is_file()]
    return [*SHIPPED[name], *extra]


def test_a_missing_shipped_sequence_fails_instead_of_being_dropped(tmp_path):
    (tmp_path / "2012-01-22").mkdir()
    (tmp_path / "2012-01-22" / "velodyne_left_False.h5").write_bytes(b"")
    with pytest.raises(AssertionError, match=r"missing .*2012-02-02"):
        sequences_to_load("nclt", tmp_path)


@pytest.fixture(scope="module")
def loaded(shared_ground_truth: Path) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    out = {}
    for name, (folder, _) in DATASETS.items():
        spec, root = load_spec(name), shared_ground_truth / folder
        out[name] = {s: spec.read_ground_truth(root, s) for s in sequences_to_load(name, root)}
    return out


@pytest.mark.parametrize("name", DATASETS)
def test_every_shipped_sequence_loads(loaded, shared_ground_truth, name):
    step_s = DATASETS[name][1]
    spec = load_spec(name)
    for seq, (ts, poses) in loaded[name].items():
        assert ts.dtype == np.int64 and poses.dtype == np.float64 and len(ts) > 20_000, seq
        assert np.all(np.diff(ts) > 0), seq
        assert np.median(np.diff(ts)) / 1e6 == pytest.approx(step_s, rel=0.02), seq
        assert 1 / step_s == pytest.approx(spec.frame_rate_hz)
        assert base.rotation_errors(poses[:, :3, :3]).max() < 1e-9, seq
        assert 1.3e15 < ts[0] < 1.6e15  # microseconds since the Unix epoch, 2012..2019
        if name != "nclt":
            assert np.all(np.abs(poses[:, 0, 3] - 5.7357e6) < 5e3)  # absolute UTM northing
            assert np.all(np.abs(poses[:, 1, 3] - 6.2e5) < 5e3)


def test_nclt_rows_match_an_independent_h5py_read(loaded, shared_ground_truth):
    spec = load_spec("nclt")
    seq = next(iter(loaded["nclt"]))
    with h5py.File(spec.ground_truth_path(shared_ground_truth / "NCLT", seq), "r") as handle:
        rows = handle["poses"][()]
    poses = loaded["nclt"][seq][1]
    np.testing.assert_array_equal(poses[:, :3, 3], rows[:, [3, 7, 11]])
    assert np.abs(poses[:, :3, :3] - rows.reshape(-1, 3, 4)[:, :, :3]).max() < 1e-14


def check_stats_reproduced(stats: pose_stats.PoseStats, train: dict[str, np.ndarray]) -> None:
    """With every training sequence the stats are reproduced exactly."""
    got = pose_stats.compute_pose_stats(train.values())
    np.testing.assert_allclose(got.mean, stats.mean, rtol=0, atol=1e-6)
    np.testing.assert_allclose(got.std, stats.std, rtol=0, atol=1e-6)


def check_stats_consistent(stats: pose_stats.PoseStats, train: dict[str, np.ndarray],
                           n_train: int) -> None:
    """The shipped subset (n1 rows) and the missing part (n2 rows) must pool into the published
    mean and std: the missing part's scatter N var - M1 - n1 n2 / N (m1 - m2)^2 must be >= 0 for
    some plausible n2 (20k..35k frames per missing sequence: the shipped ones have 25-38k)."""
    got = pose_stats.compute_pose_stats(train.values())
    n1 = sum(len(p) for p in train.values())
    m1, M1 = got.mean, n1 * got.std**2
    n2 = np.arange(20_000, 35_001)[:, None] * (n_train - len(train))
    N = n1 + n2
    m2 = (N * stats.mean - n1 * m1) / n2
    M2 = N * stats.std**2 - M1 - n1 * n2 / N * (m1 - m2) ** 2
    assert np.any(np.all(M2 >= 0, axis=1)), "no missing-sequence size reconciles the stats"
    assert np.all(np.abs(m1 - stats.mean) < stats.std / 2)  # same area, same translation columns
    assert np.all((got.std > stats.std / 2) & (got.std < stats.std * 2))


STATS_CASES = [("nclt", "NCLT_pose_stats.txt"), ("oxford", "Oxford_pose_stats.txt"),
               ("qeoxford", "QEOxford_pose_stats.txt")]


def training_part(loaded, shared_ground_truth, name, stats_file):
    spec = load_spec(name)
    root = shared_ground_truth / DATASETS[name][0]
    assert spec.pose_stats_path(root).name == stats_file
    train = {s: p for s, (_, p) in loaded[name].items() if s in spec.train}
    assert train, f"{name}: no training sequence loaded"
    return pose_stats.read_pose_stats(spec.pose_stats_path(root)), train, len(spec.train)


@pytest.mark.parametrize(("name", "stats_file"), STATS_CASES)
def test_shipped_training_translations_are_consistent_with_pose_stats(
        loaded, shared_ground_truth, name, stats_file):
    stats, train, n_train = training_part(loaded, shared_ground_truth, name, stats_file)
    if len(train) == n_train:
        pytest.skip("every training sequence present: the exact reproduction test applies")
    check_stats_consistent(stats, train, n_train)


@pytest.mark.parametrize(("name", "stats_file"), STATS_CASES)
def test_training_translations_reproduce_pose_stats(loaded, shared_ground_truth, name,
                                                    stats_file):
    stats, train, n_train = training_part(loaded, shared_ground_truth, name, stats_file)
    if len(train) < n_train:
        pytest.skip(f"{name}: exact reproduction needs all {n_train} training sequences, "
                    f"{len(train)} shipped ({', '.join(train)}); consistency is checked instead")
    check_stats_reproduced(stats, train)


def test_wrong_columns_would_not_reproduce_the_stats(loaded, shared_ground_truth):
    stats, train, n_train = training_part(loaded, shared_ground_truth, "nclt",
                                          "NCLT_pose_stats.txt")
    train = {s: p.copy() for s, p in train.items()}
    for poses in train.values():  # translation taken from the last rotation column instead
        poses[:, :3, 3] = poses[:, :3, 2]
    with pytest.raises(AssertionError):
        if len(train) < n_train:
            check_stats_consistent(stats, train, n_train)
        else:
            check_stats_reproduced(stats, train)


FIXTURE_H5 = [
    "NCLT/2012-01-22/velodyne_left_False.h5",
    "NCLT/2012-02-12/velodyne_left_False.h5",
    "QEOxford/2019-01-11-14-02-26-radar-oxford-10k/velodyne_left_False.h5",
    "QEOxford/2019-01-11-14-02-26-radar-oxford-10k/velodyne_left_calibrateFalse.h5",
]


@pytest.mark.parametrize("rel", FIXTURE_H5)
def test_fixture_rows_are_the_first_rows_of_the_real_file(shared_ground_truth, rel):
    with h5py.File(FIXTURES / rel, "r") as fix, h5py.File(shared_ground_truth / rel, "r") as real:
        assert sorted(fix) == sorted(real) == ["poses", "valid_timestamps"]
        for name in fix:
            excerpt = fix[name][()]
            assert excerpt.dtype == real[name].dtype and len(excerpt) == 50
            np.testing.assert_array_equal(excerpt, real[name][: len(excerpt)])


@pytest.mark.parametrize("rel", [
    "LICENSE-SGLoc-Apache-2.0", "NCLT/train_split.txt", "NCLT/valid_split.txt",
    "NCLT/NCLT_pose_stats.txt", "QEOxford/train_split.txt", "QEOxford/valid_split.txt",
    "QEOxford/Oxford_pose_stats.txt", "QEOxford/QEOxford_pose_stats.txt",
    "QEOxford/2019-01-11-14-02-26-radar-oxford-10k/velodyne_left.timestamps",
])
def test_fixture_text_files_are_the_start_of_the_real_file(shared_ground_truth, rel):
    excerpt = (FIXTURES / rel).read_bytes()
    assert len(excerpt) > 20
    assert (shared_ground_truth / rel).read_bytes()[: len(excerpt)] == excerpt


@pytest.mark.parametrize("name", ["nclt", "oxford"])
def test_every_real_rotation_survives_the_euler_csv_readers(loaded, tmp_path, name):
    """All rows of the shipped files: angles from SciPy (not from leader), written as NCLT
    groundtruth / Oxford INS rows with the csv module, read back through the leader readers."""
    for seq, (ts, poses) in loaded[name].items():
        angles = Rotation.from_matrix(poses[:, :3, :3]).as_euler("xyz")
        path = tmp_path / f"{seq}.csv"
        if name == "nclt":
            with open(path, "w", newline="") as handle:
                csv.writer(handle).writerows(
                    [[t, *map(repr, r)] for t, r in
                     zip(ts.tolist(), np.column_stack([poses[:, :3, 3], angles]).tolist(),
                         strict=True)])
            got = nclt.read_groundtruth_csv(path).poses
        else:
            oxford.write_ins_csv(path, ts, poses)  # translation columns; angles replaced below
            rows = list(csv.reader(path.open()))
            for row, r in zip(rows[1:], angles.tolist(), strict=True):
                row[12:15] = map(repr, r)
            with open(path, "w", newline="") as handle:
                csv.writer(handle).writerows(rows)
            got = oxford.read_ins_csv(path).poses
        # 1e-14: measured max 2.2e-15 over all shipped rows (rounding of SciPy's angles)
        assert np.abs(got[:, :3, :3] - poses[:, :3, :3]).max() < 1e-14, seq
        np.testing.assert_array_equal(got[:, :3, 3], poses[:, :3, 3])


def test_qeoxford_float32_northing_quantisation_is_visible(loaded):
    for seq, (_, qe) in loaded["qeoxford"].items():
        northing = qe[:, 0, 3]
        assert np.all(northing % 0.5 == 0), seq  # float32 spacing at 5.7e6 m
        assert len(np.unique(np.diff(np.unique(northing)) % 0.5)) == 1
        if seq in loaded["oxford"]:
            ox = loaded["oxford"][seq][1][:, 0, 3]
            assert np.mean(ox % 0.5 != 0) > 0.99  # the float64 file is not quantised
            np.testing.assert_array_equal(loaded["oxford"][seq][0], loaded["qeoxford"][seq][0])


def test_split_and_timestamps_files(loaded, shared_ground_truth):
    for name in ("nclt", "oxford"):
        spec, root = load_spec(name), shared_ground_truth / DATASETS[name][0]
        assert tuple(splits.read_split(spec.split_path(root, "train"))) == spec.train
        active, commented = splits.read_split_all(spec.split_path(root, "test"))
        assert sorted(active + commented) == sorted(spec.test)
    spec, root = load_spec("oxford"), shared_ground_truth / "QEOxford"
    for seq, (ts, _) in loaded["oxford"].items():
        stamps, chunks = oxford.read_timestamps(
            spec.sequence_dir(root, seq) / spec.layout.scan_timestamps_file)
        assert np.isin(ts, stamps).all() and set(chunks.tolist()) == {1}
