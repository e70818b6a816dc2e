"""`leader check` on a small NCLT-layout copy written by the format writers, clean and with
one fault of each kind put in on purpose; and on the real ground-truth files when present."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from leader.check import DATASET_CHECKS, SEQUENCE_CHECKS, CheckConfig, Severity, run_check
from leader.check.plot import flagged_timestamps
from leader.cli import app
from leader.data.formats import ground_truth_h5, nclt, oxford, pose_stats, splits
from leader.data.formats.base import Scan
from leader.data.sequence import MissingScanWarning, sequence_frames
from leader.data.specs import load_spec
from leader.geometry.se3 import make_pose, rot_z
from synth.motion.mounts import nclt_points
from tests import scenes

SPEC = load_spec("synthetic-nclt")
TRAIN, TEST = SPEC.train[:2], SPEC.test[:2]
FRAMES = 12
STEP_US = 200_000  # 5 Hz, 1 m per frame: 5 m/s


def poses_along(offset_y: float, n: int = FRAMES) -> np.ndarray:
    return np.stack([make_pose(rot_z(0.02 * k), [float(k), offset_y, 0.0]) for k in range(n)])


def write_sequence(root: Path, seq: str, index: int, poses: np.ndarray, hits: bool,
                   stored=nclt_points, **scan_args) -> None:
    """A sequence of box-world scans, ``stored`` as the files keep them (NCLT's: z down)."""
    stamps = 1_000_000_000 + index * 10**8 + STEP_US * np.arange(len(poses))
    scans = []
    for k, t in enumerate(stamps):
        pts = stored(scenes.scan(seed=k, columns=120, **scan_args)[:, :3])
        scans.append(pts)
        nclt.write_velodyne_sync(SPEC.scan_path(root, seq, int(t)), pts)
    ground_truth_h5.write_sgloc_h5(SPEC.ground_truth_path(root, seq), stamps, poses)
    nclt.write_groundtruth_csv(SPEC.sequence_dir(root, seq) / f"groundtruth_{seq}.csv", stamps,
                               poses)
    if hits:  # two packets per scan, spanning the scans' times
        packets = [nclt.HitsPacket(int(t) + d, Scan(p[:50], np.zeros(50, np.uint8),
                                                    np.zeros(50, np.uint8)))
                   for t, p in zip(stamps, scans, strict=True) for d in (0, STEP_US // 2)]
        nclt.write_velodyne_hits(SPEC.sequence_dir(root, seq) / "velodyne_hits.bin", packets)


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("clean")
    for i, seq in enumerate(TRAIN + TEST):
        offset = 0.3 * i  # each run a little beside the others, as driving is
        write_sequence(root, seq, i, poses_along(offset), hits=i == 0)
    splits.write_split(SPEC.split_path(root, "train"), TRAIN)
    splits.write_split(SPEC.split_path(root, "test"), TEST)
    train_poses = [ground_truth_h5.read_sgloc_h5(SPEC.ground_truth_path(root, s))[1]
                   for s in TRAIN]
    pose_stats.write_pose_stats(SPEC.pose_stats_path(root),
                                pose_stats.compute_pose_stats(train_poses))
    return root


def scan_files(root: Path, seq: str) -> list[Path]:
    return sorted(SPEC.scan_dir(root, seq).glob("*.bin"))


def stamp(path: Path) -> int:
    return int(path.stem)


@pytest.fixture(scope="module")
def corrupted(clean, tmp_path_factory) -> tuple[Path, dict[str, int]]:
    """The clean copy with six faults; returns the root and the timestamp of each fault."""
    root = tmp_path_factory.mktemp("corrupted") / "copy"
    shutil.copytree(clean, root)
    faults = {}
    truncated = scan_files(root, TRAIN[0])[3]
    truncated.write_bytes(truncated.read_bytes()[:-3])
    faults["truncated"] = stamp(truncated)
    deleted = scan_files(root, TRAIN[1])[5]
    deleted.unlink()
    faults["deleted"] = stamp(deleted)
    empty = scan_files(root, TEST[0])[2]
    empty.write_bytes(b"")
    faults["empty"] = stamp(empty)
    with h5py.File(SPEC.ground_truth_path(root, TRAIN[0]), "r+") as handle:
        rows = handle["poses"][()]
        rows[7, 3] = np.nan
        handle["poses"][...] = rows
        faults["nan"] = int(handle["valid_timestamps"][7])
    with h5py.File(SPEC.ground_truth_path(root, TEST[0]), "r+") as handle:
        ts = handle["valid_timestamps"][()]
        ts[9] = ts[8]
        handle["valid_timestamps"][...] = ts
        faults["duplicate"] = int(ts[8])
    shifted = SPEC.ground_truth_path(root, TEST[1])
    ts, poses = ground_truth_h5.read_sgloc_h5(shifted)
    poses[:, 1, 3] += 20.0
    ground_truth_h5.write_sgloc_h5(shifted, ts, poses)
    return root, faults


def errors_of(report, check: str, sequence: str) -> list:
    return [f for f in report.findings
            if f.check == check and f.sequence == sequence and f.severity == Severity.ERROR]


def test_clean_copy_exits_0_with_statistics(clean, tmp_path):
    result = CliRunner().invoke(app, ["check", str(clean), "--dataset", "synthetic-nclt",
                                      "--json", str(tmp_path / "f.json"), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "OK: 0 errors, 0 warnings" in result.output
    data = json.loads((tmp_path / "f.json").read_text())
    assert data["ok"] and data["counts"]["error"] == 0 and data["counts"]["warning"] == 0
    assert data["sequences"] == {**dict.fromkeys(TRAIN, "train"), **dict.fromkeys(TEST, "test")}
    info = {(f["check"], f["sequence"]): f for f in data["findings"]}
    assert info[("pose_rows", TRAIN[0])]["values"]["poses"] == FRAMES
    assert info[("scan_pairing", TEST[0])]["values"]["max_scan_pose_gap_s"] == 0.0
    assert info[("test_distance", TEST[1])]["values"]["test_distance_max_m"] == pytest.approx(
        0.6, abs=1e-9)  # run 3 lies 0.9 m beside run 0, 0.6 m beside run 1
    assert info[("pose_stats", "")]["values"]["mean_difference_m"] < 1e-9
    assert info[("scan_ranges", TRAIN[0])]["values"]["range_median_m"] > 1.0
    ground = info[("scan_ground", TRAIN[0])]["values"]  # the box world's sensor: 1.8 m
    assert ground["ground_found_fraction"] == 1.0 and ground["tilt_deg"] < 0.5
    assert ground["sensor_height_m"] == pytest.approx(1.8, abs=0.05)


def _ground_copy(root: Path, **kwargs) -> Path:
    """One training and one test sequence of scans written with ``write_sequence(**kwargs)``."""
    for i, seq in enumerate((TRAIN[0], TEST[0])):
        write_sequence(root, seq, i, poses_along(0.3 * i), hits=False, **kwargs)
    splits.write_split(SPEC.split_path(root, "train"), TRAIN[:1])
    splits.write_split(SPEC.split_path(root, "test"), TEST[:1])
    return root


def _ground_findings(root: Path) -> list:
    report = run_check(SPEC, root, CheckConfig(progress=False))
    return [f for f in report.findings if f.check == "scan_ground"]


def test_scans_stored_z_up_against_a_z_down_spec_are_an_error(tmp_path):
    """The box-world scans written as they are (z up), under the spec's sensor_up = "-z": read
    that way their ground lies above the sensor; the other up axis finds it on every scan."""
    root = _ground_copy(tmp_path, stored=lambda p: p)
    found = _ground_findings(root)
    errors = [f for f in found if f.severity == Severity.ERROR]
    assert {f.sequence for f in errors} == {TRAIN[0], TEST[0]}
    assert all("5 of 5 sampled scans" in f.message and "stored z up" in f.message
               and "sensor_up = '-z'" in f.message and str(SPEC.source) in f.message
               for f in errors)
    result = CliRunner().invoke(app, ["check", str(root), "--dataset", "synthetic-nclt",
                                      "--no-progress"])
    assert result.exit_code == 1 and "scan_ground" in result.output
    quiet = CliRunner().invoke(app, ["check", str(root), "--dataset", "synthetic-nclt",
                                     "--no-progress", "--ground-scans", "0"])
    assert quiet.exit_code == 0, quiet.output  # the check is off, nothing else is wrong


def test_scans_without_ground_or_far_from_the_height_prior_are_warnings(tmp_path):
    no_ground = _ground_copy(tmp_path / "a", stored=lambda p: nclt_points(p[p[:, 2] > 0.0]))
    warned = [f for f in _ground_findings(no_ground) if f.severity == Severity.WARNING]
    assert len(warned) == 2 and all("no ground plane on 5 of 5" in f.message for f in warned)
    high = _ground_findings(_ground_copy(tmp_path / "b", sensor_height=2.5))
    warned = [f for f in high if f.severity == Severity.WARNING]
    assert len(warned) == 2 and all("m above the fitted ground" in f.message
                                    and "prior is 1.35 m" in f.message for f in warned)
    heights = [f.values["sensor_height_m"] for f in high if f.severity == Severity.INFO]
    assert heights == pytest.approx([2.5, 2.5], abs=0.05)  # the spec's prior: 1.35 m


def test_deep_reads_packets_and_raw_poses(clean):
    report = run_check(SPEC, clean, CheckConfig(deep=True, progress=False))
    assert report.ok
    hits = [f for f in report.findings if f.check == "velodyne_hits"]
    assert len(hits) == 1 and hits[0].values == {"packets": 2 * FRAMES, "packets_per_scan": 2.0}
    raw = [f for f in report.findings if f.check == "raw_ground_truth"]
    assert [f.count for f in raw] == [FRAMES] * 4


def test_deep_faults_in_packets_raw_poses_rotations_and_extra_scans(clean, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(clean, root)
    hits = SPEC.sequence_dir(root, TRAIN[0]) / "velodyne_hits.bin"
    hits.write_bytes(hits.read_bytes()[:-5])
    csv_path = SPEC.sequence_dir(root, TRAIN[1]) / f"groundtruth_{TRAIN[1]}.csv"
    lines = csv_path.read_text().splitlines(keepends=True)
    fields = lines[2].split(",")
    lines[2] = ",".join([fields[0], "nan", *fields[2:]])  # x of the third row
    csv_path.write_text("".join(lines))
    with h5py.File(SPEC.ground_truth_path(root, TEST[1]), "r+") as handle:
        rows = handle["poses"][()]
        rows[4, :3] *= 1.01  # the first row of R no longer a unit vector
        handle["poses"][...] = rows
        turned = int(handle["valid_timestamps"][4])
    last = stamp(scan_files(root, TEST[0])[-1])
    shutil.copy(scan_files(root, TEST[0])[0], SPEC.scan_path(root, TEST[0], last + 10**7))
    report = run_check(SPEC, root, CheckConfig(deep=True, progress=False))
    packets = errors_of(report, "velodyne_hits", TRAIN[0])
    assert len(packets) == 1 and "truncated" in packets[0].message
    nan_rows = [f for f in report.findings if f.check == "raw_ground_truth"
                and f.severity == Severity.WARNING]
    assert [(f.sequence, f.count) for f in nan_rows] == [(TRAIN[1], 1)]
    rotations = errors_of(report, "rotations", TEST[1])
    assert len(rotations) == 1 and rotations[0].frames == (turned,)
    outside = [f for f in report.findings if f.check == "scan_pairing"
               and f.severity == Severity.WARNING]
    assert [(f.sequence, f.frames) for f in outside] == [(TEST[0], (last + 10**7,))]
    assert len(report.of(Severity.ERROR)) == 2


def test_every_fault_is_named_and_the_exit_status_is_1(corrupted, tmp_path):
    root, faults = corrupted
    png = tmp_path / "tracks.png"
    result = CliRunner().invoke(app, ["check", str(root), "--dataset", "synthetic-nclt",
                                      "--json", str(tmp_path / "f.json"), "--plot", str(png),
                                      "--no-progress"])
    assert result.exit_code == 1, result.output
    assert "FAILED" in result.output
    report = run_check(SPEC, root, CheckConfig(progress=False))
    expected = {  # (check, sequence, words of the message, the frame named)
        "truncated": ("scan_files", TRAIN[0], "truncated"),
        "deleted": ("scan_files", TRAIN[1], "no scan file"),
        "empty": ("scan_files", TEST[0], "zero-length"),
        "nan": ("pose_rows", TRAIN[0], "NaN"),
        "duplicate": ("timestamps", TEST[0], "more than once"),
    }
    for fault, (check, seq, words) in expected.items():
        hits = [f for f in errors_of(report, check, seq) if words in f.message]
        assert len(hits) == 1, (fault, report.findings)
        assert hits[0].frames == (faults[fault],), fault
    shifted = errors_of(report, "test_distance", TEST[1])
    assert len(shifted) == 1 and shifted[0].count == FRAMES
    # 20.9 m off its own route, 20.6 m from the training run 0.3 m beside it
    assert "more than 5 m" in shifted[0].message and "up to 20.6 m" in shifted[0].message
    assert len(report.of(Severity.ERROR)) == 6  # nothing else is reported as an error
    data = json.loads((tmp_path / "f.json").read_text())
    assert not data["ok"] and data["counts"]["error"] == 6
    assert Image.open(png).size[0] > 100
    assert set(flagged_timestamps(report, TEST[1])) == set(report.tracks[TEST[1]][0])


def test_the_loader_announces_the_scans_it_skips(corrupted):
    root, faults = corrupted
    with pytest.warns(MissingScanWarning, match=f"1 of {FRAMES} posed frames"):
        frames = sequence_frames(SPEC, root, TRAIN[1])
    assert len(frames) == FRAMES - 1 and faults["deleted"] not in {f.timestamp for f in frames}


def test_distance_threshold_and_motion_outliers(corrupted):
    root, _ = corrupted
    report = run_check(SPEC, root, CheckConfig(max_test_distance_m=25.0, max_speed_mps=4.0,
                                               progress=False))
    assert not errors_of(report, "test_distance", TEST[1])  # 20.6 m is within 25 m
    motion = [f for f in report.findings if f.check == "motion" and f.severity == Severity.WARNING]
    assert {f.sequence for f in motion} == set(TRAIN + TEST)  # 5 m/s everywhere exceeds 4


def test_oxford_layout_sizes_and_timestamps_list(tmp_path):
    spec = load_spec("synthetic-oxford")
    stamps = 2_000_000_000 + 50_000 * np.arange(6)
    for i, seq in enumerate((spec.train[0], spec.test[0])):
        poses = poses_along(0.1 * i, 6)
        for t in stamps:
            pts = scenes.scan(seed=int(t) % 7, columns=60)[:, :3]
            oxford.write_velodyne_bin(spec.scan_path(tmp_path, seq, int(t)), pts,
                                      np.ones(len(pts)))
        ground_truth_h5.write_sgloc_h5(spec.ground_truth_path(tmp_path, seq), stamps, poses)
        oxford.write_timestamps(spec.sequence_dir(tmp_path, seq) / "velodyne_left.timestamps",
                                stamps[:-1])  # the last scan is not listed
    bad = spec.scan_path(tmp_path, spec.test[0], int(stamps[1]))
    bad.write_bytes(bad.read_bytes()[:-4])  # 16-byte points: 4 bytes short
    corrupt = spec.scan_path(tmp_path, spec.train[0], int(stamps[2]))
    corrupt.write_bytes(np.full((4, 2000), np.nan, "<f4").tobytes())  # right size, NaN points
    config = CheckConfig(sequences=(spec.train[0], spec.test[0]), progress=False)
    report = run_check(spec, tmp_path, config)
    trunc = errors_of(report, "scan_files", spec.test[0])
    assert len(trunc) == 1 and "16 bytes" in trunc[0].message
    nan_scan = errors_of(report, "scan_files", spec.train[0])
    assert len(nan_scan) == 1 and "non-finite" in nan_scan[0].message
    assert nan_scan[0].frames == (int(stamps[2]),)
    listed = [f for f in report.findings if f.check == "scan_timestamps"]
    assert {f.sequence for f in listed} == {spec.train[0], spec.test[0]}
    assert all(f.frames == (int(stamps[-1]),) and f.severity == Severity.WARNING
               for f in listed)


def test_registries_hold_every_check():
    assert list(SEQUENCE_CHECKS) == ["pose_rows", "timestamps", "rotations", "motion",
                                     "scan_pairing", "scan_sizes", "scan_content",
                                     "scan_ground", "scan_timestamps", "raw_ground_truth",
                                     "velodyne_hits"]
    assert list(DATASET_CHECKS) == ["pose_stats", "test_distance"]


SHARED = {  # spec: (folder, the training and test sequences shipped)
    "nclt": ("NCLT", ("2012-01-22", "2012-02-02", "2012-02-12", "2012-02-19")),
    "qeoxford": ("QEOxford", ("2019-01-11-14-02-26", "2019-01-15-13-06-37")),
}


@pytest.mark.shared_data
@pytest.mark.parametrize("name", SHARED)
def test_real_ground_truth(shared_ground_truth, name):
    """The shipped SGLoc files (some runs, no scans): no error; the test frames far from the
    training runs present are listed as warnings (with all four training runs fewer are)."""
    folder, seqs = SHARED[name]
    report = run_check(load_spec(name), shared_ground_truth / folder, CheckConfig(
        ground_truth_only=True, sequences=seqs, progress=False))
    assert report.ok, report.of(Severity.ERROR)
    rows = {f.sequence: f.count for f in report.findings if f.check == "pose_rows"}
    assert set(rows) == set(seqs) and min(rows.values()) > 20_000
    far = {f.sequence for f in report.findings
           if f.check == "test_distance" and f.severity == Severity.WARNING}
    for seq in (s for s in seqs if report.sequences[s] == "test"):
        stats = next(f for f in report.findings if f.check == "test_distance"
                     and f.sequence == seq and f.severity == Severity.INFO).values
        assert stats["test_distance_median_m"] < 1.0  # the same roads, driven again
        assert (seq in far) == (stats["test_distance_max_m"] > 5.0)
