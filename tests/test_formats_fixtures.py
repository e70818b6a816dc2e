"""The loaders on the committed SGLoc excerpts in fixtures/sgloc (real data, 50 rows each)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from leader.data.formats import base, oxford, pose_stats, splits
from leader.data.specs import load_spec

CASES = [  # spec, dataset folder, sequence, median frame step (s)
    ("nclt", "NCLT", "2012-01-22", 0.2),
    ("nclt", "NCLT", "2012-02-12", 0.2),
    ("oxford", "QEOxford", "2019-01-11-14-02-26", 0.05),
    ("qeoxford", "QEOxford", "2019-01-11-14-02-26", 0.05),
]


@pytest.fixture(scope="module")
def sgloc(fixtures_dir: Path) -> Path:
    return fixtures_dir / "sgloc"


def test_licence_and_readme_sit_beside_the_excerpts(sgloc):
    assert "Apache License" in (sgloc / "LICENSE-SGLoc-Apache-2.0").read_text()
    assert "SGLoc" in (sgloc / "README.md").read_text()
    total = sum(p.stat().st_size for p in sgloc.parent.rglob("*") if p.is_file())
    assert total < 200_000


@pytest.mark.parametrize(("name", "folder", "sequence", "step_s"), CASES)
def test_fixture_ground_truth_loads_through_the_spec(sgloc, name, folder, sequence, step_s):
    spec = load_spec(name)
    ts, poses = spec.read_ground_truth(sgloc / folder, sequence)
    with h5py.File(spec.ground_truth_path(sgloc / folder, sequence), "r") as handle:
        rows, raw_ts = handle["poses"][()], handle["valid_timestamps"][()]
    np.testing.assert_array_equal(ts, raw_ts)
    assert np.all(np.diff(ts) > 0)
    assert np.median(np.diff(ts)) / 1e6 == pytest.approx(step_s, rel=0.05)
    assert base.rotation_errors(poses[:, :3, :3]).max() < 1e-9
    t_cols = [3, 7, 11] if rows.dtype == np.float64 else [9, 10, 11]
    np.testing.assert_array_equal(poses[:, :3, 3], rows[:, t_cols].astype(np.float64))


def test_qeoxford_float32_northing_is_quantised_and_oxford_is_not(sgloc):
    seq = "2019-01-11-14-02-26"
    _, qe = load_spec("qeoxford").read_ground_truth(sgloc / "QEOxford", seq)
    _, ox = load_spec("oxford").read_ground_truth(sgloc / "QEOxford", seq)
    assert np.all(qe[:, 0, 3] % 0.5 == 0) and qe[:, 0, 3].min() > 5.7e6
    assert np.mean(ox[:, 0, 3] % 0.5 != 0) > 0.9


def test_fixture_timestamps_file_covers_the_ground_truth(sgloc):
    spec = load_spec("oxford")
    seq_dir = spec.sequence_dir(sgloc / "QEOxford", "2019-01-11-14-02-26")
    ts, chunks = oxford.read_timestamps(seq_dir / spec.layout.scan_timestamps_file)
    raw = [tuple(int(v) for v in line.split()) for line in
           (seq_dir / "velodyne_left.timestamps").read_text().splitlines()]
    assert ts.tolist() == [r[0] for r in raw] and set(chunks.tolist()) == {1}
    gt_ts, _ = spec.read_ground_truth(sgloc / "QEOxford", "2019-01-11-14-02-26")
    assert np.isin(gt_ts, ts).all()


@pytest.mark.parametrize("name", ["nclt", "oxford", "qeoxford"])
def test_fixture_split_files_agree_with_the_spec(sgloc, name):
    spec = load_spec(name)
    root = sgloc / ("NCLT" if name == "nclt" else "QEOxford")
    lines = spec.split_path(root, "train").read_text().splitlines()
    assert splits.read_split(spec.split_path(root, "train")) == [ln for ln in lines if ln]
    assert tuple(splits.read_split(spec.split_path(root, "train"))) == spec.train
    active, commented = splits.read_split_all(spec.split_path(root, "test"))
    raw = spec.split_path(root, "test").read_text().splitlines()
    assert active == [ln for ln in raw if ln and not ln.startswith("#")]
    assert sorted(active + commented) == sorted(spec.test)


@pytest.mark.parametrize(("folder", "name"), [("NCLT", "nclt"), ("QEOxford", "oxford"),
                                              ("QEOxford", "qeoxford")])
def test_fixture_pose_stats_parse(sgloc, folder, name):
    spec = load_spec(name)
    path = spec.pose_stats_path(sgloc / folder)
    stats = pose_stats.read_pose_stats(path)
    np.testing.assert_array_equal(np.stack(stats), np.loadtxt(path))
