"""The loaders on the real SGLoc ground-truth files (LEADER_SHARED_DATA; skipped otherwise).

Only some sequences are shipped: every test works on the sequences present and says so when
it cannot do the full check (the pose stats need all four training sequences).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from leader.data.formats import base, oxford, pose_stats, splits
from leader.data.specs import DatasetSpec, load_spec

pytestmark = pytest.mark.shared_data

DATASETS = {"nclt": ("NCLT", 0.2), "oxford": ("QEOxford", 0.05), "qeoxford": ("QEOxford", 0.05)}


def present(spec: DatasetSpec, root: Path, sequences: tuple[str, ...]) -> list[str]:
    return [s for s in sequences if spec.ground_truth_path(root, s).is_file()]


@pytest.fixture(scope="module")
def loaded(shared_ground_truth: Path) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    out = {}
    for name, (folder, _) in DATASETS.items():
        spec, root = load_spec(name), shared_ground_truth / folder
        seqs = present(spec, root, spec.sequences)
        assert seqs, f"{name}: no ground-truth file found under {root}"
        out[name] = {s: spec.read_ground_truth(root, s) for s in seqs}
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


def check_stats(stats: pose_stats.PoseStats, train: dict[str, np.ndarray], n_train: int) -> str:
    """Exact reproduction with every training sequence, else consistency of the shipped part."""
    got = pose_stats.compute_pose_stats(train.values())
    if len(train) == n_train:
        np.testing.assert_allclose(got.mean, stats.mean, rtol=0, atol=1e-6)
        np.testing.assert_allclose(got.std, stats.std, rtol=0, atol=1e-6)
        return "reproduced"
    # The shipped subset (n1 rows) and the missing one (n2 rows) must pool into the published
    # mean and std: the missing part's scatter N var - M1 - n1 n2 / N (m1 - m2)^2 must be >= 0
    # for some plausible n2 (20k..35k frames per missing sequence).
    n1 = sum(len(p) for p in train.values())
    m1, M1 = got.mean, n1 * got.std**2
    n2 = np.arange(20_000, 35_001)[:, None] * (n_train - len(train))
    N = n1 + n2
    m2 = (N * stats.mean - n1 * m1) / n2
    M2 = N * stats.std**2 - M1 - n1 * n2 / N * (m1 - m2) ** 2
    assert np.any(np.all(M2 >= 0, axis=1)), "no missing-sequence size reconciles the stats"
    assert np.all(np.abs(m1 - stats.mean) < stats.std / 2)  # same area, same translation columns
    assert np.all((got.std > stats.std / 2) & (got.std < stats.std * 2))
    return f"consistent ({len(train)} of {n_train} training sequences shipped)"


@pytest.mark.parametrize(("name", "stats_file"), [
    ("nclt", "NCLT_pose_stats.txt"), ("oxford", "Oxford_pose_stats.txt"),
    ("qeoxford", "QEOxford_pose_stats.txt"),
])
def test_training_translations_reproduce_pose_stats(loaded, shared_ground_truth, name,
                                                    stats_file):
    spec = load_spec(name)
    root = shared_ground_truth / DATASETS[name][0]
    assert spec.pose_stats_path(root).name == stats_file
    train = {s: p for s, (_, p) in loaded[name].items() if s in spec.train}
    assert train, f"{name}: no training sequence shipped"
    verdict = check_stats(pose_stats.read_pose_stats(spec.pose_stats_path(root)), train,
                          len(spec.train))
    print(f"{name}: pose stats {verdict}")


def test_wrong_columns_would_not_reproduce_the_stats(loaded, shared_ground_truth):
    spec = load_spec("nclt")
    stats = pose_stats.read_pose_stats(spec.pose_stats_path(shared_ground_truth / "NCLT"))
    train = {s: p.copy() for s, (_, p) in loaded["nclt"].items() if s in spec.train}
    for poses in train.values():  # translation taken from the last rotation column instead
        poses[:, :3, 3] = poses[:, :3, 2]
    with pytest.raises(AssertionError):
        check_stats(stats, train, len(spec.train))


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
