"""Dataset specs: the registry, the published splits and constants, validation errors, and a
synthetic dataset written through the format writers and read back through its spec."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from leader.data import specs
from leader.data.formats import ground_truth_h5, nclt, oxford, pose_stats, splits
from leader.data.learning import preprocess_config_for
from leader.errors import ConfigError
from leader.geometry import se3

PUBLISHED = {
    "nclt": (("2012-01-22", "2012-02-02", "2012-02-18", "2012-05-11"),
             ("2012-02-12", "2012-02-19", "2012-03-31", "2012-05-26")),
    "oxford": (("2019-01-11-14-02-26", "2019-01-14-12-05-52", "2019-01-14-14-48-55",
                "2019-01-18-15-20-12"),
               ("2019-01-15-13-06-37", "2019-01-17-13-26-39", "2019-01-17-14-03-00",
                "2019-01-18-14-14-42")),
}
PUBLISHED["qeoxford"] = PUBLISHED["oxford"]


def test_every_toml_file_is_registered_and_loads():
    on_disk = sorted(p.name for p in specs.DATASETS_DIR.glob("*.toml"))
    assert on_disk == sorted(specs.REGISTRY.values())
    for name in specs.REGISTRY:
        spec = specs.load_spec(name)
        assert spec.name == name and spec.sensor == "hdl32e"
        assert spec.source == specs.DATASETS_DIR / specs.REGISTRY[name]
        assert not set(spec.train) & set(spec.test)


@pytest.mark.parametrize("name", PUBLISHED)
def test_real_specs_carry_the_published_split(name):
    spec = specs.load_spec(name)
    assert (spec.train, spec.test) == PUBLISHED[name]
    assert spec.synthetic is False and spec.split("test") == spec.test


def test_rectification_frame_rate_and_extrinsics():
    nclt_spec, ox_spec = specs.load_spec("nclt"), specs.load_spec("oxford")
    assert nclt_spec.rectification.ransac_iterations == 100
    assert ox_spec.rectification.ransac_iterations == 1000
    assert specs.load_spec("qeoxford").rectification.ransac_iterations == 1000
    assert (nclt_spec.frame_rate_hz, ox_spec.frame_rate_hz) == (5.0, 20.0)
    np.testing.assert_allclose(nclt_spec.extrinsics["body_to_velodyne"].pose(),
                               nclt.body_to_velodyne(), atol=1e-15)
    assert nclt_spec.ground_truth.apply_extrinsic == ""  # the references apply none
    for name, xyzrpy in oxford.EXTRINSICS_XYZRPY.items():
        ext = ox_spec.extrinsics[name]
        assert (*ext.xyz_m, *ext.rpy_rad) == xyzrpy
    assert ox_spec.ground_truth.format == "sgloc_h5"
    assert specs.load_spec("qeoxford").ground_truth.format == "qeoxford_h5"


@pytest.mark.parametrize("name", sorted(specs.REGISTRY))
def test_every_layout_declares_its_z_down_sensor_frame(name):
    """NCLT's velodyne_sync and the Oxford SDK's points are z down, and so are the synthetic
    files written in their layouts: the rectification must turn them up first."""
    spec = specs.load_spec(name)
    assert spec.rectification.sensor_up == "-z"
    assert preprocess_config_for(spec).rectify.sensor_up == "-z"


def test_spec_paths_agree_with_the_format_modules(tmp_path):
    n, o = specs.load_spec("nclt"), specs.load_spec("oxford")
    assert n.scan_path(tmp_path, "2012-01-22", 5) == nclt.sync_scan_path(tmp_path, "2012-01-22", 5)
    assert o.scan_path(tmp_path, "2019-01-11-14-02-26", 5) == oxford.velodyne_scan_path(
        tmp_path, "2019-01-11-14-02-26", 5)
    raw_gt = n.sequence_dir(tmp_path, "2012-01-22") / n.ground_truth.raw_file.format(
        sequence="2012-01-22")
    assert raw_gt == nclt.groundtruth_csv_path(tmp_path, "2012-01-22")
    assert o.sequence_dir(tmp_path, "x") / o.ground_truth.raw_file == oxford.ins_path(tmp_path, "x")
    assert o.split_path(tmp_path, "test") == tmp_path / "valid_split.txt"
    with pytest.raises(ConfigError, match="split"):
        o.split("val")  # type: ignore[arg-type]


NCLT_TOML = (specs.DATASETS_DIR / "nclt.toml").read_text()

BAD_SPECS = {
    "missing field": (("sensor = \"hdl32e\"\n", ""), r"sensor: expected str, missing"),
    "wrong type": (("frame_rate_hz = 5.0", "frame_rate_hz = \"fast\""),
                   r"frame_rate_hz: expected int or float, got 'fast'"),
    "bool for number": (("frame_rate_hz = 5.0", "frame_rate_hz = true"), r"frame_rate_hz"),
    "negative rate": (("frame_rate_hz = 5.0", "frame_rate_hz = -5.0"),
                      r"frame_rate_hz: expected a positive number"),
    "unknown key": (("synthetic = false", "synthetic = false\ncolour = 3"),
                    r"colour: unknown key"),
    "unknown nested key": (("ransac_n = 3", "ransac_n = 3\nseed = 1"),
                           r"rectification\.seed: unknown key"),
    "unknown sensor": (("sensor = \"hdl32e\"", "sensor = \"vlp16\""),
                       r"sensor: expected one of \['hdl32e'\]"),
    "unknown scan format": (("scan_format = \"nclt_sync_bin\"", "scan_format = \"las\""),
                            r"layout\.scan_format: expected one of"),
    "unknown gt format": (("format = \"sgloc_h5\"", "format = \"kitti\""),
                          r"ground_truth\.format: expected one of"),
    "overlapping split": (("test = [\"2012-02-12\"", "test = [\"2012-01-22\""),
                          r"split\.test: expected no sequence in both train and test"),
    "bad template": (("sequence_dir = \"{sequence}\"", "sequence_dir = \"{date}\""),
                     r"layout\.sequence_dir: expected a path template"),
    "absolute path": (("file = \"velodyne_left_False.h5\"", "file = \"/etc/passwd\""),
                      r"ground_truth\.file: expected a path relative"),
    "both rpy forms": (("rpy_deg = [0.807, 0.166, -90.703]",
                        "rpy_deg = [0.807, 0.166, -90.703]\nrpy_rad = [0.0, 0.0, 0.0]"),
                       r"extrinsics\.body_to_velodyne\.rpy_deg/rpy_rad: expected exactly one"),
    "short triple": (("xyz_m = [0.002, -0.004, -0.957]", "xyz_m = [0.002, -0.004]"),
                     r"extrinsics\.body_to_velodyne\.xyz_m: expected three finite numbers"),
    "unknown extrinsic": (("apply_extrinsic = \"\"", "apply_extrinsic = \"lidar\""),
                          r"ground_truth\.apply_extrinsic: expected '' or one of"),
    "bad pairing": (("pairing = \"exact\"", "pairing = \"closest\""),
                    r"ground_truth\.pairing: expected one of"),
    "zero iterations": (("ransac_iterations = 100", "ransac_iterations = 0"),
                        r"rectification\.ransac_iterations: expected >= 1"),
    "bad up axis": (("sensor_up = \"-z\"", "sensor_up = \"down\""),
                    r"rectification\.sensor_up: expected one of \['\+z', '-z'\], got 'down'"),
    "not toml": (("[split]", "[split"), r"not valid TOML"),
}


@pytest.mark.parametrize(("edit", "message"), BAD_SPECS.values(), ids=BAD_SPECS.keys())
def test_invalid_specs_name_file_field_and_expectation(tmp_path, edit, message):
    old, new = edit
    assert old in NCLT_TOML
    path = tmp_path / "broken.toml"
    path.write_text(NCLT_TOML.replace(old, new, 1))
    with pytest.raises(ConfigError, match=re.escape(str(path)) + r".*" + message):
        specs.load_spec(path)


def test_load_by_path_and_unknown_names(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(NCLT_TOML.replace('name = "nclt"', 'name = "mine"'))
    assert specs.load_spec(path).name == "mine"
    assert specs.load_spec(str(path)).source == path
    with pytest.raises(ConfigError, match=r"registered name \['nclt'"):
        specs.load_spec("kitti")


def write_synthetic_nclt(root: Path, spec: specs.DatasetSpec) -> dict[str, tuple]:
    """What the synthetic-world generator does, through the public writers only."""
    rng = np.random.default_rng(8)
    written = {}
    for k, seq in enumerate(spec.sequences):
        ts = 1_900_000_000_000_000 + k * 10**9 + 200_000 * np.arange(6)
        poses = np.stack([se3.random_pose(rng, 50.0) for _ in ts])
        ground_truth_h5.write_sgloc_h5(spec.ground_truth_path(root, seq), ts, poses)
        pts = rng.uniform(-60, 90, (100, 3))
        nclt.write_velodyne_sync(spec.scan_path(root, seq, ts[0]), pts, rng.integers(0, 256, 100))
        written[seq] = (ts, poses, pts)
    splits.write_split(spec.split_path(root, "train"), list(spec.train))
    splits.write_split(spec.split_path(root, "test"), list(spec.test))
    stats = pose_stats.compute_pose_stats(written[s][1] for s in spec.train)
    pose_stats.write_pose_stats(spec.pose_stats_path(root), stats)
    return written


def test_synthetic_nclt_written_by_writers_is_read_by_the_spec(tmp_path):
    spec = specs.load_spec("synthetic-nclt")
    assert spec.synthetic and spec.layout.format == "nclt"
    written = write_synthetic_nclt(tmp_path, spec)
    assert tuple(splits.read_split(spec.split_path(tmp_path, "train"))) == spec.train
    for seq, (ts, poses, pts) in written.items():
        got_ts, got = spec.read_ground_truth(tmp_path, seq)
        np.testing.assert_array_equal(got_ts, ts)
        assert np.abs(got - poses).max() < 1e-12
        scan_ts, paths = nclt.list_sync_scans(tmp_path, seq)
        assert scan_ts.tolist() == [ts[0]]
        assert np.abs(spec.read_scan(paths[0]).points - pts).max() <= 0.0025 + 1e-9
    stats = pose_stats.read_pose_stats(spec.pose_stats_path(tmp_path))
    np.testing.assert_allclose(stats.mean, np.concatenate(
        [written[s][1][:, :3, 3] for s in spec.train]).mean(0), rtol=1e-14)


def test_apply_extrinsic_right_multiplies(tmp_path):
    path = tmp_path / "applied.toml"
    applied = 'apply_extrinsic = "body_to_velodyne"'
    path.write_text(NCLT_TOML.replace('apply_extrinsic = ""', applied))
    spec = specs.load_spec(path)
    T = se3.pose_from_xyzrpy(10, 20, 30, 0.1, 0.2, 0.3)
    ground_truth_h5.write_sgloc_h5(spec.ground_truth_path(tmp_path, "2012-01-22"), [1], T[None])
    _, got = spec.read_ground_truth(tmp_path, "2012-01-22")
    np.testing.assert_allclose(got[0], T @ nclt.body_to_velodyne(), atol=1e-12)
