"""The dataset generator: presets vs specs, determinism, shards, resume, CLI, split files."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import typer
from PIL import Image
from typer.testing import CliRunner

from leader.data.formats import nclt, splits
from leader.data.sequence import sequence_frames, split_frames, split_sequences
from leader.data.specs import load_spec
from leader.errors import ConfigError, FormatError
from synth.cli import synth_command, synth_presets_command
from synth.output import generate as gen
from synth.output.presets import PRESETS, dataset_preset

FRAMES = 3  # per sequence: 9 frames of nclt-tiny per generation


def tree(root: Path) -> dict[str, str]:
    """SHA-256 of every file under ``root``, by relative path."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def run(root: Path, seed: int = 0, **kw) -> gen.GenerationReport:
    cfg = gen.make_config("nclt-tiny", seed, max_frames=FRAMES)
    return gen.generate(cfg, root, progress=False, **kw)


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("full")
    report = run(root)
    assert report.frames_written == 3 * FRAMES
    return root


# ----------------------------------------------------------------------------- presets
@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_agree_with_their_specs(name: str) -> None:
    p = PRESETS[name]
    spec = p.load_spec()
    assert spec.layout.format == p.layout
    assert set(p.train) <= set(spec.train) and set(p.test) <= set(spec.test)
    assert p.train and p.test
    if name.endswith("-paper"):
        assert (p.train, p.test) == (spec.train, spec.test)
    seasons = p.season_indices()
    assert len(set(seasons)) == len(seasons)  # every sequence its own visit of the city
    assert seasons == tuple(sorted(spec.sequences).index(s) for s in p.sequences)
    if p.layout == "oxford":
        assert [m.name for m in p.mounts] == ["velodyne_left", "velodyne_right"]
        assert 36000 % (p.sensor.columns or 1) == 0  # png azimuths on the 0.01 deg grid


def test_preset_and_config_validation(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown"):
        dataset_preset("nclt-huge")
    with pytest.raises(ConfigError, match="frame_rate_hz"):
        dataset_preset("nclt-tiny", frame_rate_hz=3.0)
    with pytest.raises(ConfigError, match="format"):
        gen.make_config("nclt-tiny", formats=("kitti",))
    with pytest.raises(ConfigError, match="layout"):
        gen.make_config("nclt-tiny", formats=("oxford",))
    assert gen.parse_shard(None) == (0, 1) and gen.parse_shard("2/5") == (2, 5)
    for bad in ("5/5", "1", "a/b", "-1/2"):
        with pytest.raises(ConfigError):
            gen.parse_shard(bad)


# ----------------------------------------------------------------------------- the dataset
def test_generated_nclt_tiny_is_read_by_the_loaders(full: Path) -> None:
    spec = load_spec("synthetic-nclt")
    preset = dataset_preset("nclt-tiny")
    assert split_sequences(spec, full, "train") == preset.train
    assert split_sequences(spec, full, "test") == preset.test  # fewer than the spec lists
    frames = split_frames(spec, full, "train") + split_frames(spec, full, "test")
    assert len(frames) == 3 * FRAMES
    steps = {np.diff([f.timestamp for f in frames if f.sequence == s]).tolist()[0]
             for s in preset.sequences}
    assert steps == {round(1e6 / preset.frame_rate_hz)}
    scan = spec.read_scan(frames[0].path)
    assert len(scan.points) > 20_000 and scan.laser_id.max() == 31
    config = json.loads((full / gen.CONFIG_FILE).read_text())
    assert config["preset"] == "nclt-tiny" and config["seed"] == 0
    assert config["max_frames"] == FRAMES and "numpy" in config["versions"]


def test_split_files_in_the_root_take_precedence(tmp_path: Path, full: Path) -> None:
    spec = load_spec("synthetic-nclt")
    assert split_sequences(spec, tmp_path, "test") == spec.test  # no split file: the spec's
    splits.write_split(spec.split_path(tmp_path, "test"), ["2030-10-15", "2030-07-15"])
    assert split_sequences(spec, tmp_path, "test") == ("2030-10-15", "2030-07-15")
    assert {f.sequence for f in split_frames(spec, full, "test")} == {"2030-07-15"}
    with pytest.raises(FormatError):  # what the spec's list alone would have asked for
        sequence_frames(spec, full, spec.test[1])


def test_same_seed_same_bytes_other_seed_other_bytes(full: Path, tmp_path: Path) -> None:
    run(tmp_path / "again")
    assert tree(tmp_path / "again") == tree(full)
    run(tmp_path / "other", seed=1)
    a, b = tree(full), tree(tmp_path / "other")
    scans = [k for k in a if "velodyne_sync" in k]
    assert len(scans) == 3 * FRAMES and all(a[k] != b.get(k) for k in scans)


def test_two_shards_equal_one_run(full: Path, tmp_path: Path) -> None:
    root = tmp_path / "sharded"
    first = run(root, shard=(0, 2))
    spec = load_spec("synthetic-nclt")
    frames = split_frames(spec, root, "train")  # a shard alone is a readable dataset
    assert {f.timestamp - min(g.timestamp for g in frames if g.sequence == f.sequence)
            for f in frames} == {0, 2_000_000}
    second = run(root, shard=(1, 2))
    assert first.frames_written + second.frames_written == 3 * FRAMES
    assert tree(root) == tree(full)


def test_interrupted_generation_resumes_to_the_same_bytes(full: Path, tmp_path: Path,
                                                          monkeypatch) -> None:
    root = tmp_path / "resumed"
    real = gen.simulate_frame
    calls = {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 4:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(gen, "simulate_frame", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run(root)
    monkeypatch.setattr(gen, "simulate_frame", real)
    _, paths = nclt.list_sync_scans(root, "2030-01-15")
    assert len(paths) == FRAMES
    paths[1].unlink()  # and one lost file
    assert not [p for p in root.rglob("*") if p.name.endswith(".tmp")]
    report = run(root)
    assert report.frames_written == 3 * FRAMES - 4 + 1
    assert tree(root) == tree(full)
    assert run(root).frames_written == 0  # complete: nothing to redo


def test_a_root_of_another_configuration_is_refused(full: Path) -> None:
    with pytest.raises(ConfigError, match="another configuration"):
        run(full, seed=7)


@pytest.mark.slow
def test_worker_pool_equals_one_process(full: Path, tmp_path: Path) -> None:
    run(tmp_path / "pool", workers=2)
    assert tree(tmp_path / "pool") == tree(full)


# ----------------------------------------------------------------------------- the CLI
def test_cli_end_to_end_with_previews(tmp_path: Path) -> None:
    app = typer.Typer()
    app.command("synth")(synth_command)
    app.command("presets")(synth_presets_command)
    runner = CliRunner()
    listed = runner.invoke(app, ["presets"], env={"COLUMNS": "200"})
    assert listed.exit_code == 0 and "oxford-paper" in listed.output
    out = tmp_path / "cli"
    result = runner.invoke(app, ["synth", "--preset", "nclt-tiny", "--out", str(out),
                                 "--frames", "1", "--preview", "--seed", "3",
                                 "--format", "nclt,native", "--no-progress"],
                           env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "3 sequences, 3 frames" in " ".join(result.output.split())  # however it wraps
    for name in ("city.png", "scan_2030-01-15.png"):
        with Image.open(out / "preview" / name) as image:
            assert image.size[0] >= 800 and sum(c > 0 for c in image.convert("L").histogram()) > 20
    assert len(list((out / "native").rglob("*.npz"))) == 3 + 3  # frames + poses files
    assert json.loads((out / gen.CONFIG_FILE).read_text())["overrides"]["formats"] == [
        "nclt", "native"]
    bad = runner.invoke(app, ["synth", "--preset", "nclt-tiny", "--out", str(out),
                              "--shard", "3/2"])
    assert bad.exit_code != 0


# ----------------------------------------------------------------------------- pieces
def test_district_frames_and_knot_poses() -> None:
    from synth.motion.mounts import compose
    from synth.motion.trajectory import Trajectory
    from synth.output.sequences import frame_times, road_district
    from synth.world.city import preset
    from synth.world.roads import generate_roads

    roads = generate_roads(preset("small").road_params(), np.random.default_rng(0))
    district = road_district(roads, (132.0, 132.0))
    assert 0 < len(district.edges) < len(roads.edges)
    assert all(np.abs(e.centerline_p2).max() <= 66.0 + 1e-6 for e in district.edges)
    with pytest.raises(ConfigError):
        road_district(roads, (10.0, 10.0))
    p = dataset_preset("nclt-paper")  # 5 Hz frames, 10 Hz revolutions
    traj = Trajectory(10_000 * np.arange(101, dtype=np.int64) + 7,
                      np.tile(np.eye(4), (101, 1, 1)))
    assert frame_times(traj, p, None).tolist() == [7 + 200_000 * k for k in range(5)]
    assert len(frame_times(traj, p, 2)) == 2
    rng = np.random.default_rng(0)
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[:, :3, 3] = rng.normal(size=(5, 3))
    traj = Trajectory(np.arange(5, dtype=np.int64) * 50_000, poses)
    T_bs = dataset_preset("nclt-tiny").mounts[0].T_body_sensor_44
    knots = gen.KnotPoses(traj, T_bs, 50_000, np.linspace(0.0, 0.1, 11))
    for t in (0.0, 0.03, 0.1, 0.0123):  # knots and a time between them
        want = compose(traj.pose_at(50_000 + round(t * 1e6)), T_bs)
        np.testing.assert_allclose(knots(t), want, atol=1e-12)
    assert np.array_equal(knots(0.0), compose(poses[1], T_bs))  # exact at a sample
