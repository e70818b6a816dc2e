"""Ablation machinery: the Cartesian "w/o ST" grid, its non-cyclic encoder, per-quartile poses,
the study registry and its tables."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from leader.config import ProjectionConfig
from leader.data.augment import AugmentConfig
from leader.data.specs import load_spec
from leader.errors import ConfigError
from leader.eval.ablate import QUICK, StudySetting, run_ablation
from leader.eval.ablate.context import AblationContext
from leader.eval.ablate.setting import select_data
from leader.geometry.grids import cartesian_offset_m, voxel_points
from leader.geometry.se3 import make_pose, pose_error, rot_z
from leader.model import LeaderNet, make_config
from leader.pose import reliability_groups
from leader.preprocess import PreprocessConfig, preprocess_scan
from leader.relocalizer import Relocalizer
from tests import scenes
from tests.fitting import overfit_tiny

CARTESIAN = ProjectionConfig(grid="cartesian", max_range=50.0)
CART_PRE = PreprocessConfig(projection=CARTESIAN, phase_align=False)
T_GT = make_pose(rot_z(0.4), [12.0, -7.0, 1.0])


def _scan(seed: int = 3, columns: int = 1000) -> np.ndarray:
    return scenes.scan(seed=seed, columns=columns, azimuth_offset=0.37 * 2 * math.pi / columns,
                       max_range=50.0)


def test_cartesian_grid_voxelizes_xyz_with_the_same_voxel_size():
    scan = preprocess_scan(_scan(), CART_PRE)
    assert scan.coords_m3.min() >= 0
    centres = voxel_points(scan.coords_m3, 1, CARTESIAN)
    # Each kept point lies inside its voxel: the grid is plain (x, y, z) / delta.
    assert np.abs(centres - scan.points_m3).max() <= CARTESIAN.voxel_size / 2 + 1e-9
    offset_idx = cartesian_offset_m(CARTESIAN) / CARTESIAN.voxel_size
    expected = np.floor(scan.points_m3[:, :2] / CARTESIAN.voxel_size) + offset_idx
    assert np.abs(scan.coords_m3[:, :2] - expected).max() <= 1  # float rounding at edges
    radial = np.hypot(scan.points_m3[:, 0], scan.points_m3[:, 1])
    np.testing.assert_allclose(scan.features_m3[:, 0], radial, rtol=1e-5, atol=1e-4)


def test_cartesian_grid_is_not_a_shift_under_yaw():
    """A quarter turn re-grids a Cartesian scan; on the cylinder it is a shift of 256 bins."""
    scan = _scan()
    turned = scan.copy()
    turned[:, :3] = scan[:, :3] @ rot_z(math.pi / 2).T
    cyl = PreprocessConfig(phase_align=False, rectifier="none")
    a, b = preprocess_scan(scan, cyl), preprocess_scan(turned, cyl)
    shifted = a.coords_m3.copy()
    shifted[:, 0] = (shifted[:, 0] + 256) % 1024
    assert {tuple(c) for c in shifted} == {tuple(c) for c in b.coords_m3}
    cart = replace(CART_PRE, rectifier="none")
    ca, cb = preprocess_scan(scan, cart), preprocess_scan(turned, cart)
    assert {tuple(c) for c in ca.coords_m3} != {tuple(c) for c in cb.coords_m3}


def _seam_influence(projection: ProjectionConfig) -> float:
    """|d out(voxel at axis-0 index 0) / d in(voxel at the last index)| of the tiny encoder."""
    torch.manual_seed(0)
    model = LeaderNet(make_config("tiny", projection=projection)).eval()
    last = 1023 if projection.grid == "cylindrical" else 2 * 250  # the far end of axis 0
    coords = torch.tensor([[0, 10, 5], [last, 10, 5], [1, 10, 5], [last - 1, 10, 5]])
    feats = torch.rand(4, 3, requires_grad=True)
    out = model.encoder(model.make_input([coords], [feats]))
    first = int(torch.nonzero(out.coords[:, 1] == 0)[0])
    out.feats[first].sum().backward()
    return float(feats.grad[1].abs().sum())


def test_cylindrical_encoder_is_cyclic_and_the_cartesian_one_is_not():
    cartesian = replace(CARTESIAN, max_range=50.0)
    assert make_config("tiny", projection=cartesian).encoder.cyclic is False
    assert make_config("tiny").encoder.cyclic is True
    assert _seam_influence(ProjectionConfig()) > 1e-6  # neighbours across the seam
    assert _seam_influence(cartesian) == 0.0  # the control: 100 m apart, no path


def test_cartesian_configs_are_checked():
    with pytest.raises(ConfigError, match="grid"):
        ProjectionConfig(grid="spherical")
    with pytest.raises(ConfigError, match="phase_align"):
        PreprocessConfig(projection=CARTESIAN)
    with pytest.raises(ConfigError, match="cyclic"):
        replace(make_config("tiny"), projection=CARTESIAN)


@pytest.fixture(scope="module")
def fitted_cartesian():
    scan = _scan(columns=300)  # a sparse scan: ~3k voxels, fast steps
    model, center, _ = overfit_tiny([scan], [T_GT], CART_PRE, steps=60, lr=1e-2)
    return Relocalizer(model, center, CART_PRE), scan


def test_cartesian_model_fits_and_relocalizes(fitted_cartesian):
    reloc, scan = fitted_cartesian
    assert reloc.model.config.encoder.cyclic is False
    t_err, r_err = pose_error(reloc.predict(scan).pose, T_GT)
    assert t_err < 0.3 and r_err < 1.0, (t_err, r_err)


def test_pose_from_each_reliability_quartile(fitted_cartesian):
    reloc, scan = fitted_cartesian
    pred = reloc.predict(scan)
    groups = reliability_groups(pred.reliability, 4)
    assert sorted(np.concatenate(groups).tolist()) == list(range(len(pred.reliability)))
    assert pred.reliability[groups[0]].min() >= pred.reliability[groups[1]].max()
    t_best, _ = pose_error(reloc.solve_subset(pred, groups[0]), T_GT)
    assert t_best < 0.5
    # All points of the reliable half reproduce predict's own pose.
    np.testing.assert_allclose(reloc.solve_subset(pred, pred.selected), pred.pose, atol=1e-9)


# --- leader ablate end to end (plumbing on a tiny dataset; the trends: the slow test below) ---

TINY = StudySetting(train=replace(QUICK.train, warmup_steps=0), train_steps=1,
                    augment=AugmentConfig(), center_mode="mean", stretch_frames=4,
                    limit_test=1)


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    """One training and one test sequence of 4 sparse scans each, written in NCLT layout."""
    return scenes.write_tiny_nclt(tmp_path_factory.mktemp("ablate_data"))


def test_stretch_selection_keeps_the_test_frames_along_it(tiny_dataset):
    spec, root = tiny_dataset
    data = select_data(spec, root, replace(TINY, limit_test=0))
    assert len(data.train_frames) == 4
    assert [f.pose_44[0, 3] for f in data.test_frames] == [1.2, 1.8]  # not the far ones
    assert len(select_data(spec, root, TINY).test_frames) == 1  # limit_test
    with pytest.raises(ConfigError, match="stretch_frames"):
        select_data(spec, root, replace(TINY, stretch_frames=5))


def test_ablate_writes_every_table_and_reuses_its_runs(tiny_dataset, tmp_path):
    spec, root = tiny_dataset
    result = run_ablation(spec, root, tmp_path, TINY, ("table3", "s3", "table5"),
                          progress=False)
    t3, s3, t5 = result.tables
    assert [r[0] for r in t3.rows] == [str(m) for m in range(1, 7)]
    assert [r[1:4] for r in t3.rows][:3] == [["✗", "✗", "✗"], ["✗", "✓", "✗"],
                                            ["✗", "✓", "✓"]]
    params = {v["parameters"] for v in (row["normal"] for row in t3.values)}
    assert len(params) == 1  # the same widths with and without ST
    # One-step models may fail every frame (no time then); the slow test checks real times.
    assert all(not row["normal"]["time_ms"] <= 0 for row in t3.values)
    assert [r[0] for r in s3.rows] == ["0-25% (highest)", "25-50%", "50-75%",
                                       "75-100% (lowest)"]
    # Table 5: the paper's pitch/roll row is evaluated unlevelled, beside the levelled one;
    # each row's record names the rectifier its scans went through.
    rectifier = {r[0]: v["rectifier"] for r, v in zip(t5.rows, t5.values, strict=True)}
    assert rectifier["Pitch/roll perturbation (+-10 deg), no ground correction"] == "height"
    assert rectifier["Baseline, no ground correction"] == "height"
    assert rectifier["Pitch/roll perturbation (+-10 deg), ground-levelled"] == "patchwork"
    assert rectifier["Baseline"] == "patchwork"
    assert (tmp_path / "evals" / "st-trr" / "pitch_roll_select0.5_unlevelled").is_dir()
    summary = json.loads((tmp_path / "ablation.json").read_text())
    assert [t["key"] for t in summary["tables"]] == ["table3", "s3", "table5"]
    assert "| Method | ST |" in (tmp_path / "tables" / "table3.md").read_text()
    figures = tmp_path / "evals" / "st-trr" / "none_select0.5"
    assert (figures / "scene_error_by_reliability.png").stat().st_size > 1000
    stamp = (tmp_path / "runs" / "cart-mean" / "model.pt").stat().st_mtime_ns
    again = run_ablation(spec, root, tmp_path, TINY, ("table3",), progress=False)
    assert (tmp_path / "runs" / "cart-mean" / "model.pt").stat().st_mtime_ns == stamp
    # Read back, not re-evaluated (JSON text: failed one-step models give NaN, NaN != NaN).
    assert json.dumps(again.tables[0].values) == json.dumps(t3.values)
    ctx = AblationContext(select_data(spec, root, TINY), TINY, tmp_path / "other")
    ctx.use_checkpoint("st-trr", tmp_path / "runs" / "st-trr" / "model.pt")
    assert ctx.relocalizer("st-trr").preprocess.rectifier == "patchwork"  # as trained
    assert ctx.relocalizer("st-trr", level=False).preprocess.rectifier == "height"
    with pytest.raises(ConfigError, match="not trained as variant st-mean"):
        ctx.use_checkpoint("st-mean", tmp_path / "runs" / "st-trr" / "model.pt")
    with pytest.raises(ConfigError, match="another run"):
        run_ablation(spec, root, tmp_path, replace(TINY, train_steps=2), ("s3",),
                     progress=False)
    with pytest.raises(ConfigError, match="study"):
        run_ablation(spec, root, tmp_path, TINY, ("table9",), progress=False)


# --- the paper's trends on the quick setting (one slow test) ---

# Measured with benchmarks/measure_ablation_trends.py on a fresh nclt-tiny seed-0 world (the
# quick setting's 192 steps; copies keep the recorded heading, as in the paper's training; the
# ground fitted in the canonical frame), mean position error (m) on the 28 test frames along
# the stretch, training seeds 20 (the test's), 21, 22 and 23 (BENCHMARKS.md, "Ablation"):
#   ST + TRR normal 0.846 / 0.642 / 1.067 / 1.208, random yaw equal to it on every seed;
#   Cartesian + TRR random yaw 7.33 / 6.81 / 11.8 / 6.05 (5.0x-11.0x the ST error);
#   ST + mean loss 0.888 / 0.699 / 0.977 / 0.801: TRR 0.95x / 0.92x / 1.09x / 1.51x; over four
#   more seeds (24-27) 1.18x / 1.38x / 0.75x / 1.01x, and 1.14x / 1.03x / 1.08x / 0.88x with the
#   code before the canonical fit: at this budget the seed decides by +-25 %, so the test
#   allows TRR up to MEAN_LOSS_SLACK above the mean loss on its seed, and 2 of the 8 measured
#   seeds lie beyond that;
#   quartile scene errors 2.35, 1.93, 6.64, 13.13 / 1.85, 2.74, 5.32, 11.95 / 2.75, 2.83, 6.41,
#   13.18 / 2.22, 3.08, 5.44, 14.74: the top two quartiles swap on seed 20, so only
#   Q2 < Q3 < Q4 and Q1 < Q3 are asserted;
#   quartile poses: the top quartile below the bottom one on every seed (0.87-1.47 against
#   3.45-5.53), the order between them varies.
# On one torch thread (tools/test.sh's xdist workers; Intel sandbox, 2026-12-21, seeds 20 / 21):
#   ST + TRR 0.821 / 0.727 m, random yaw equal; Cartesian random yaw 9.03 / 6.80 m (11x / 9.4x);
#   mean loss 0.885 / 0.765 m (TRR 0.93x / 0.95x); quartile scene errors 2.38, 2.04, 7.17,
#   13.62 / 1.96, 3.10, 5.63, 9.91; quartile poses 1.32 .. 2.85 / 0.84 .. 3.57: all hold.
YAW_RATIO = 3.0  # the acceptance: w/o ST, random yaw costs >= 3x the error with ST
YAW_TOLERANCE = 0.10  # with ST, random yaw within 10 % of the normal error (measured: equal)
MEAN_LOSS_SLACK = 1.2  # TRR error <= this x the mean loss's (measured 0.75x-1.51x)


def trend_setting() -> StudySetting:
    """The quick setting on the convergence test's stretch (its run is the ST + TRR variant)."""
    from tests.test_convergence import FIRST, TRAIN_RUN

    return replace(QUICK, train_sequence=TRAIN_RUN, first=FIRST)


TRAINED_HERE = ("cart-trr", "st-mean")  # the trend variants the convergence run is not


def train_trend_variants(out: Path) -> dict[str, Path]:
    """Generate world 0 into ``out`` and train the other two trend variants there (the
    generator is deterministic, so this is the convergence run's world, frame for frame)."""
    from synth.output.generate import generate, make_config

    generate(make_config("nclt-tiny", 0), out / "data", progress=False)
    data = select_data(load_spec("synthetic-nclt"), out / "data", trend_setting())
    ctx = AblationContext(data, trend_setting(), out, progress=False)
    return {variant: ctx.checkpoint(variant) for variant in TRAINED_HERE}


def _shared_checkpoint(root):
    """The STEPS-step run of tests/test_convergence.py (not its one-epoch control)."""
    from leader.checkpoint import load_checkpoint

    return max(root.glob("run*/model.pt"), key=lambda p: load_checkpoint(p).extra["steps"])


@pytest.mark.slow
def test_the_trend_variants_are_the_ones_asked_for(trend_variants):
    """Trained beside the convergence run (tests/conftest.py): each on its grid, with its loss."""
    from leader.checkpoint import load_checkpoint
    from leader.eval.ablate.variants import VARIANTS

    assert sorted(trend_variants) == sorted(TRAINED_HERE)
    for name, path in trend_variants.items():
        ckpt = load_checkpoint(path)
        assert ckpt.extra["train"]["loss"] == VARIANTS[name].loss
        assert ckpt.preprocess.projection.grid == VARIANTS[name].grid


@pytest.mark.slow
def test_the_papers_trends_hold_on_the_quick_setting(convergence_run, trend_variants,
                                                     tmp_path):
    from leader.eval.ablate.trends import measure_trends

    root, run = convergence_run
    setting = trend_setting()
    data = select_data(run.spec, root / "data", setting)
    assert [f.timestamp for f in data.test_frames] == [f.timestamp for f in run.held_out]
    ctx = AblationContext(data, setting, tmp_path, progress=False)
    # each checked: trained as that variant of this setting (recipe, preprocessing, centre)
    ctx.use_checkpoint("st-trr", _shared_checkpoint(root))
    for variant, path in trend_variants.items():
        ctx.use_checkpoint(variant, path)
    t = measure_trends(ctx)
    print(t)
    assert t.cart_random_yaw_m >= YAW_RATIO * t.st_random_yaw_m, t
    assert abs(t.st_random_yaw_m - t.st_normal_m) <= YAW_TOLERANCE * t.st_normal_m, t
    q_scene = t.quartile_scene_m
    assert all(np.diff(q_scene[1:]) > 0) and q_scene[0] < q_scene[2], t
    assert t.quartile_pose_m[0] < t.quartile_pose_m[-1], t
    assert t.st_normal_m <= MEAN_LOSS_SLACK * t.mean_loss_m, t
    assert t.st_time_ms > 0 and t.cart_time_ms > 0
