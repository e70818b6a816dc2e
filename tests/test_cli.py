"""The command line as a new user meets it: each bad input gets a clear message and a non-zero
exit status, never a traceback or a silent success."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from leader import cli
from leader.checkpoint import save_checkpoint
from leader.geometry.rectify import RECTIFIERS
from leader.loss import LOSSES
from leader.model.network import PRESETS, LeaderNet, make_config
from leader.pose import SOLVERS
from leader.preprocess import PreprocessConfig
from leader.train.precision import PRECISIONS
from leader.train.schedule import SCHEDULES

ROOT = Path(__file__).resolve().parents[1]
# A device that does not exist here, whatever the machine.
ABSENT_CUDA = "cuda:99" if torch.cuda.is_available() else "cuda"


@pytest.fixture(scope="module")
def paths(tmp_path_factory) -> tuple[Path, Path]:
    """(an existing file standing for a checkpoint, an existing folder standing for a root)."""
    base = tmp_path_factory.mktemp("cli")
    (base / "model.pt").write_bytes(b"")
    return base / "model.pt", base


def eval_args(paths, *extra: str) -> list[str]:
    ckpt, root = paths
    return ["eval", "--checkpoint", str(ckpt), "--dataset", "synthetic-nclt", "--root",
            str(root), *extra]


def train_args(paths, *extra: str) -> list[str]:
    _, root = paths
    return ["train", "--dataset", "synthetic-nclt", "--root", str(root), "--out",
            str(root / "run"), *extra]


BAD_EVAL = [
    (["--solver", "typo"], "'typo' is not one of 'sc2pcr', 'ransac'"),
    (["--yaw", "abc"], "yaw: expected 'none', 'random' or an angle in degrees, got 'abc'"),
    (["--split", "valid"], "'valid' is not one of 'train', 'test'"),
    (["--device", ABSENT_CUDA], "asked for, but"),
    (["--device", "tpu"], "device: expected"),
    (["--every", "0"], "--every"),
    (["--phase-passes", "0"], "--phase-passes"),
    (["--select-ratio", "0"], "expected a number in (0, 1]"),
]
BAD_TRAIN = [
    (["--center", "foo"], "'foo' is not one of 'public', 'mean'"),
    (["--preset", "huge"], "'huge' is not one of 'full', 'tiny'"),
    (["--loss", "l2"], "'l2' is not one of 'trr', 'mean', 'matching'"),
    (["--schedule", "linear"], "'linear' is not one of 'step', 'cosine'"),
    (["--rectifier", "ransac"], "'ransac' is not one of 'patchwork', 'height', 'none'"),
    (["--device", ABSENT_CUDA], "asked for, but"),
    (["--lr", "0"], "expected a finite number > 0"),
    (["--lr-gamma", "1.5"], "expected a number in (0, 1]"),
    (["--epochs", "0"], "--epochs"),
    (["--precision", "fp16"], "'fp16' is not one of 'fp32', 'bf16', 'fp64'"),
    (["--val-split", "valid"], "'valid' is not one of 'train', 'test' or ''"),
    (["--workers", "-1"], "--workers"),
    (["--fresh-copies", "2"], "--fresh-copies"),
    (["--voxel-size", "0"], "expected a finite number > 0"),
    (["--azimuth-bins", "1000"], "expected a multiple of phase_bins=16, got 1000"),
    (["--azimuth-bins", "8"], "expected a multiple of phase_bins=16, got 8"),
]


def assert_refused(result, message: str) -> None:
    flat = " ".join(result.output.replace("│", " ").split())  # rich wraps and boxes messages
    assert result.exit_code == 2, result.output
    assert message in flat, result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


@pytest.mark.parametrize(("extra", "message"), BAD_EVAL, ids=[a[0] for a, _ in BAD_EVAL])
def test_eval_refuses_bad_options(paths, extra, message):
    assert_refused(CliRunner().invoke(cli.app, eval_args(paths, *extra)), message)


@pytest.mark.parametrize(("extra", "message"), BAD_TRAIN, ids=[a[0] for a, _ in BAD_TRAIN])
def test_train_refuses_bad_options(paths, extra, message):
    assert_refused(CliRunner().invoke(cli.app, train_args(paths, *extra)), message)


def test_check_refuses_bad_options(paths):
    _, root = paths
    runner = CliRunner()
    assert_refused(runner.invoke(cli.app, ["check", str(root / "absent"), "--dataset",
                                           "synthetic-nclt"]), "does not exist")
    assert_refused(runner.invoke(cli.app, ["check", str(root), "--dataset", "synthetic-nclt",
                                           "--max-test-distance", "-1"]),
                   "expected a finite number > 0")


def test_ablate_refuses_a_device_that_is_absent(paths):
    _, root = paths
    result = CliRunner().invoke(cli.app, ["ablate", "--dataset", "synthetic-nclt", "--root",
                                          str(root), "--out", str(root / "abl"), "--device",
                                          ABSENT_CUDA])
    assert_refused(result, "asked for, but")
    assert not (root / "abl").exists()


def test_synth_refuses_an_unknown_backend_before_any_work(tmp_path):
    result = CliRunner().invoke(cli.app, ["synth", "--preset", "nclt-tiny", "--out",
                                          str(tmp_path / "d"), "--backend", "embree"])
    assert_refused(result, "'embree' is not one of 'open3d', 'trimesh', 'mujoco'")
    assert not (tmp_path / "d").exists()


def test_choices_mirror_the_library_registries():
    from synth.cli import BACKEND_NAMES
    from synth.sensor.raycast import BACKENDS

    assert list(BACKEND_NAMES) == list(BACKENDS)
    pairs = [(cli.Preset, PRESETS), (cli.Loss, LOSSES), (cli.Schedule, SCHEDULES),
             (cli.Rectifier, RECTIFIERS), (cli.Solver, SOLVERS), (cli.Center, ("public", "mean")),
             (cli.Split, ("train", "test")), (cli.Precision, PRECISIONS)]
    for enum, registry in pairs:
        assert [m.value for m in enum] == list(registry), enum


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """The real entry point (main(): library errors to one line), in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "leader.cli", *args], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=120)


def test_checkpoint_with_wrong_weight_shapes_is_one_clear_error(tmp_path):
    model = LeaderNet(make_config("tiny"))
    state = model.state_dict()
    name = next(k for k, v in state.items() if v.ndim == 2)
    ckpt = tmp_path / "model.pt"
    save_checkpoint(ckpt, model, PreprocessConfig(projection=model.config.projection), [0, 0, 0])
    payload = torch.load(ckpt, weights_only=True)
    payload["state_dict"][name] = payload["state_dict"][name].T.contiguous()  # wrong shape
    torch.save(payload, ckpt)
    proc = run_cli("eval", "--checkpoint", str(ckpt), "--dataset", "synthetic-nclt", "--root",
                   str(tmp_path))
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert "\n" not in err, err  # one line, however long the path: it stays copyable
    assert f"{ckpt}: field 'state_dict'" in err and "size mismatch" in err and name in err
    assert "Traceback" not in proc.stderr + proc.stdout


def _train_configs(paths, monkeypatch, *extra: str) -> dict:
    """The (config, data, pre) ``leader train`` hands to the workflow for ``extra``."""
    import leader.train.workflow as workflow

    seen = {}

    def capture(spec, root, out, config, data, pre, **kwargs):
        seen.update(config=config, data=data, pre=pre)
        raise SystemExit(0)

    monkeypatch.setattr(workflow, "train_on_dataset", capture)
    result = CliRunner().invoke(cli.app, train_args(paths, *extra))
    assert result.exit_code == 0, result.output
    return seen


def test_train_passes_the_voxel_grid_to_the_preprocessing(paths, monkeypatch):
    p = _train_configs(paths, monkeypatch, "--voxel-size", "0.3", "--azimuth-bins", "672")
    assert (p["pre"].projection.voxel_size, p["pre"].projection.azimuth_bins) == (0.3, 672)
    p = _train_configs(paths, monkeypatch)
    assert (p["pre"].projection.voxel_size, p["pre"].projection.azimuth_bins) == (0.2, 1024)


def test_train_passes_the_augmentation_offsets(paths, monkeypatch):
    from leader.data.augment import AugmentConfig

    a = _train_configs(paths, monkeypatch, "--augment-copies", "2", "--augment-xy-sigma",
                       "1.0", "--augment-z-sigma", "0.2")["data"].augment
    assert (a.copies, a.xy_sigma_m, a.z_sigma_m) == (2, 1.0, 0.2)
    # The CLI's literal defaults are the config's.
    assert _train_configs(paths, monkeypatch)["data"].augment == AugmentConfig()
    bad = CliRunner().invoke(cli.app, train_args(paths, "--augment-xy-sigma", "-1"))
    assert bad.exit_code == 2 and "augment-xy-sigma" in bad.output


def test_train_passes_the_weight_decay(paths, monkeypatch):
    assert _train_configs(paths, monkeypatch, "--weight-decay", "0.05")["config"].weight_decay \
        == 0.05
    assert _train_configs(paths, monkeypatch)["config"].weight_decay == 0.0  # the paper's Adam
    bad = CliRunner().invoke(cli.app, train_args(paths, "--weight-decay", "-1"))
    assert bad.exit_code == 2 and "weight-decay" in bad.output


def test_train_passes_the_dropout(paths, monkeypatch):
    assert _train_configs(paths, monkeypatch, "--dropout", "0.1")["config"].dropout == 0.1
    assert _train_configs(paths, monkeypatch)["config"].dropout == 0.0  # the paper's: none
    bad = CliRunner().invoke(cli.app, train_args(paths, "--dropout", "1"))
    assert bad.exit_code == 2 and "dropout" in bad.output


@pytest.fixture
def demo_configs(monkeypatch) -> list:
    """The DemoConfig of every `leader demo` invoked in the test, which then stops."""
    import leader.demo as demo

    seen = []

    def capture(out, cfg):
        seen.append(cfg)
        raise SystemExit(0)

    monkeypatch.setattr(demo, "run_demo", capture)
    return seen


def test_demo_options_reach_its_config(tmp_path, demo_configs):
    import leader.demo as demo

    seen = demo_configs
    runner = CliRunner()
    assert runner.invoke(cli.app, ["demo", "--out", str(tmp_path)]).exit_code == 0
    assert seen[-1] == demo.DemoConfig()
    result = runner.invoke(cli.app, ["demo", "--out", str(tmp_path), "--epochs", "3",
                                     "--voxel-size", "0.2", "--azimuth-bins", "1024",
                                     "--fresh-copies", "0.25", "--augment-xy-sigma", "0.5",
                                     "--weight-decay", "0", "--train-seed", "21",
                                     "--coordinate-scale", "12.5"])
    assert result.exit_code == 0, result.output
    cfg = seen[-1]
    assert (cfg.train.epochs, cfg.projection.voxel_size, cfg.projection.azimuth_bins,
            cfg.fresh_copies, cfg.train.weight_decay, cfg.train.seed, cfg.seed
            ) == (3, 0.2, 1024, 0.25, 0.0, 21, 0)
    assert cfg.train == dataclasses.replace(demo.DEMO_RECIPE, epochs=3, weight_decay=0.0,
                                            seed=21, coordinate_scale=12.5)
    assert cfg.augment == dataclasses.replace(demo.DEMO_AUGMENT, xy_sigma_m=0.5)
    result = runner.invoke(cli.app, ["demo", "--out", str(tmp_path), "--augment-copies", "1",
                                     "--dropout", "0.1", "--loss", "mean",
                                     "--select-ratio", "0.75"])
    assert result.exit_code == 0, result.output
    assert seen[-1] == dataclasses.replace(
        demo.DemoConfig(), augment=dataclasses.replace(demo.DEMO_AUGMENT, copies=1),
        select_ratio=0.75,
        train=dataclasses.replace(demo.DEMO_RECIPE, dropout=0.1, loss="mean"))
    assert cfg.projection.max_range == demo.DemoConfig().projection.max_range
    assert cfg.train_steps == 0  # --epochs replaces the step budget
    result = runner.invoke(cli.app, ["demo", "--out", str(tmp_path), "--preset", "oxford-tiny"])
    assert result.exit_code == 0, result.output
    assert seen[-1] == dataclasses.replace(demo.DemoConfig(), dataset_preset="oxford-tiny")
    assert_refused(runner.invoke(cli.app, ["demo", "--azimuth-bins", "100"]),
                   "expected a multiple of phase_bins=16, got 100")
    assert_refused(runner.invoke(cli.app, ["demo", "--select-ratio", "1.5"]),
                   "expected a number in (0, 1], got 1.5")
    # The help states the demo's grid, so it must follow DEMO_PROJECTION.
    output = runner.invoke(cli.app, ["demo", "--help"]).output
    help_text = " ".join(output.replace("│", " ").split())
    grid = demo.DEMO_PROJECTION
    assert f"the demo's {grid.voxel_size:g};" in help_text
    assert f"the demo's {grid.azimuth_bins};" in help_text
    assert f"the demo's {demo.DEMO_AUGMENT.xy_sigma_m:g};" in help_text
    assert f"the demo's {demo.DEMO_AUGMENT.copies})." in help_text
    assert f"the demo's {demo.DEMO_GROUND_CLEARANCE:g};" in help_text
    assert f"the demo's {demo.DEMO_RECIPE.weight_decay:g};" in help_text
    assert f"the demo's {demo.DEMO_RECIPE.seed})." in help_text
    assert f"the demo's {demo.DEMO_RECIPE.coordinate_scale:g}; the paper's 1)." in help_text
    assert_refused(runner.invoke(cli.app, ["demo", "--coordinate-scale", "0"]),
                   "expected a finite number > 0, got 0.0")
    assert f"the demo's {demo.DemoConfig().select_ratio:.1f}: every point;" in help_text


def test_demo_ground_options(tmp_path, demo_configs):
    import leader.demo as demo
    from leader.data.specs import load_spec

    seen = demo_configs
    runner = CliRunner()
    for args, expected in (([], demo.DEMO_GROUND_CLEARANCE), (["--keep-ground"], None),
                           (["--ground-clearance", "0.5"], 0.5)):
        result = runner.invoke(cli.app, ["demo", "--out", str(tmp_path), *args])
        assert result.exit_code == 0, result.output
        assert seen[-1].ground_clearance == expected
    both = runner.invoke(cli.app, ["demo", "--keep-ground", "--ground-clearance", "0.5"])
    assert both.exit_code == 2 and "not both" in both.output
    pre = demo.demo_preprocess(seen[-1], load_spec("synthetic-nclt"))
    assert pre.ground_clearance == 0.5 and pre.projection == demo.DEMO_PROJECTION


def test_train_passes_the_ground_clearance(paths, monkeypatch):
    import leader.demo as demo

    assert _train_configs(paths, monkeypatch)["pre"].ground_clearance is None
    pre = _train_configs(paths, monkeypatch, "--ground-clearance", "0.25")["pre"]
    assert pre.ground_clearance == 0.25
    output = CliRunner().invoke(cli.app, ["train", "--help"]).output
    assert f"the demo's is {demo.DEMO_GROUND_CLEARANCE:g})" in " ".join(
        output.replace("│", " ").split())


def test_the_max_range_reaches_the_projection(paths, monkeypatch, tmp_path, demo_configs):
    import leader.demo as demo

    assert _train_configs(paths, monkeypatch)["pre"].projection.max_range == 100.0
    pre = _train_configs(paths, monkeypatch, "--max-range", "60")["pre"]
    assert pre.projection.max_range == 60.0
    runner = CliRunner()
    result = runner.invoke(cli.app, ["demo", "--out", str(tmp_path), "--max-range", "60"])
    assert result.exit_code == 0, result.output
    assert demo_configs[-1].projection == dataclasses.replace(demo.DEMO_PROJECTION,
                                                              max_range=60.0)
    assert_refused(runner.invoke(cli.app, ["demo", "--max-range", "-5"]),
                   "expected a finite number > 0, got -5.0")
    help_text = " ".join(runner.invoke(cli.app, ["demo", "--help"]).output
                         .replace("│", " ").split())
    assert f"the demo's {demo.DEMO_PROJECTION.max_range:g}, the paper's" in help_text
