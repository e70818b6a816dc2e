"""The demo's acceptance checks read the right numbers and can fail."""

from __future__ import annotations

import copy
from dataclasses import replace

import pytest

from leader.config import to_dict
from leader.demo import (
    DemoConfig,
    _reliable_half_text,
    _solver_points,
    acceptance,
    demo_figures,
    scene_error_lines,
)
from leader.errors import ConfigError


def _summary() -> dict:
    overall = {"mean_translation_m": 0.4, "median_translation_m": 0.3, "mean_rotation_deg": 1.0,
               "within_m": {"0.5": 0.7}}
    return {"eval": {"overall": overall, "median_selected_residual_m": 0.8,
                     "median_reliable_half_residual_m": 0.8},
            "eval_random_yaw": {"overall": dict(overall, mean_translation_m=0.42)},
            "yaw_study": [{"pose_translation_change_m": 1e-13, "pose_rotation_change_deg": 0.1}],
            "seconds": {"total": 800.0}, "config": {"train": {"loss": "trr"}},
            "select_ratio": 0.5}


def test_a_run_that_meets_every_target_passes():
    assert all(c.met for c in acceptance(_summary()))


def test_each_target_can_fail():
    edits = [
        ("seconds", "total", 901.0),
        ("eval", "median_reliable_half_residual_m", 1.5),
    ]
    for section, key, value in edits:
        s = copy.deepcopy(_summary())
        s[section][key] = value
        assert sum(not c.met for c in acceptance(s)) == 1
    for key, value in (("median_translation_m", 0.6), ("mean_rotation_deg", 2.5)):
        s = copy.deepcopy(_summary())
        s["eval"]["overall"][key] = value
        s["eval_random_yaw"]["overall"][key] = value
        assert sum(not c.met for c in acceptance(s)) == 1, key
    s = copy.deepcopy(_summary())
    s["eval"]["overall"]["within_m"]["0.5"] = 0.4
    assert [c.name for c in acceptance(s) if not c.met] == ["frames under 0.5 m"]
    s = copy.deepcopy(_summary())
    s["eval_random_yaw"]["overall"]["mean_translation_m"] = 0.5  # +25 %
    assert [c.name for c in acceptance(s) if not c.met] == [
        "random yaw: change of the mean errors"]
    s = copy.deepcopy(_summary())
    s["yaw_study"].append({"pose_translation_change_m": 0.3, "pose_rotation_change_deg": 0.0})
    assert [c.name for c in acceptance(s) if not c.met] == ["yaw study: largest pose change"]


def test_the_yaw_study_turns_by_one_stride_of_the_demos_grid():
    from leader.config import ProjectionConfig
    from leader.demo import yaw_angles_deg
    from leader.preprocess import PreprocessConfig

    paper = PreprocessConfig()
    assert yaw_angles_deg(paper) == (5.625, 90.0, 180.0, 1.0, 2.8125, 33.3)
    coarse = PreprocessConfig(projection=ProjectionConfig(voxel_size=0.3, azimuth_bins=672))
    step = yaw_angles_deg(coarse)[0]
    assert abs(step * 672 / 360 - 16) < 1e-12  # one stride of the encoder, in azimuth bins


def test_the_demo_reads_its_world_with_the_spec_of_the_presets_layout(tmp_path, monkeypatch):
    import synth.output.generate as generate
    from leader.demo import DemoConfig, _generate

    seen = []

    def fake_generate(cfg, root, preview=True):
        seen.append(cfg.preset.name)
        return generate.GenerationReport(root, {"run": 0}, 0)

    monkeypatch.setattr(generate, "generate", fake_generate)
    for preset, spec_name in (("nclt-tiny", "synthetic-nclt"), ("oxford-tiny", "synthetic-oxford")):
        sequences, spec = _generate(DemoConfig(dataset_preset=preset), tmp_path)
        assert spec.name == spec_name and sequences == {"run": 0}
    assert seen == ["nclt-tiny", "oxford-tiny"]


def test_the_step_budget_gives_the_same_compute_whatever_the_training_split():
    from dataclasses import replace

    from leader.demo import DemoConfig, _train_config, demo_epochs, demo_steps

    # nclt-tiny worlds 0-4 (146, 149, 146, 144, 148 training frames) and oxford-tiny (74), each
    # with three moved copies per frame, batch 4, and their samples' mean input voxels
    # (measured on the demo's data): worlds 0 and 1 keep their 4,088 and 4,023 steps, the
    # sparser worlds get more, in proportion.
    cfg = DemoConfig()
    worlds = [(146, 8030.1), (149, 7933.0), (146, 6288.2), (144, 6463.4), (148, 5646.8),
              (74, 6418.0)]
    epochs = [_train_config(cfg, 4 * n, v).epochs for n, v in worlds]
    assert epochs == [28, 27, 35, 35, 39, 68]
    assert [e * n for e, (n, _) in zip(epochs, worlds, strict=True)] == \
        [4088, 4023, 5110, 5040, 5772, 5032]
    assert demo_steps(cfg, cfg.reference_voxels) == cfg.train_steps
    assert demo_steps(cfg, 2 * cfg.reference_voxels) == 2693  # 4,040 / 1.5, not / 2
    assert demo_steps(cfg, cfg.reference_voxels / 3) == 6060  # 1.5x, not 3x
    assert demo_epochs(1, 4, 10) == 10 and demo_epochs(10_000, 4, 10) == 1  # at least one
    explicit = replace(cfg, train=replace(cfg.train, epochs=3), train_steps=0)
    assert _train_config(explicit, 4 * 146, 5000.0).epochs == 3
    for bad in ({"reference_voxels": 0.0}, {"step_scale_limits": (1.2, 1.5)}):
        with pytest.raises(ConfigError, match="step_scale_limits"):
            replace(cfg, **bad)


def test_the_mean_input_voxels_read_held_and_cached_samples(tmp_path):
    import numpy as np

    from leader.data.cache import CacheEntry, SampleCache
    from leader.data.learning import TrainingSample, save_sample
    from leader.data.stream import CachedSamples
    from leader.train.workflow import mean_input_voxels

    def sample(n: int) -> TrainingSample:
        return TrainingSample(np.zeros((n, 3), np.int64), np.zeros((n, 3), np.float32),
                              np.zeros((1, 3), np.int64), np.zeros((1, 3), np.float32))

    held = [sample(n) for n in (10, 20, 60)]
    assert mean_input_voxels(held) == 30.0
    assert mean_input_voxels(held, at_most=2) == 35.0  # the first and the last
    for i, s in enumerate(held):
        save_sample(tmp_path / f"s{i}.npz", s)
    cache = SampleCache(tmp_path, tuple(CacheEntry(f"s{i}", i, 0) for i in range(3)))
    assert mean_input_voxels(CachedSamples(cache)) == 30.0
    with pytest.raises(ConfigError, match="no training samples"):
        mean_input_voxels([])


def test_the_time_budget_keeps_room_for_the_evaluations():
    from dataclasses import replace

    from leader.demo import DemoConfig, _steps_text, training_budget

    cfg = DemoConfig()  # 900 s less 20 s, and 6.5 steps' time per test frame at 4 passes
    budget = training_budget(cfg, 78, 100.0)
    assert budget.deadline == pytest.approx(100 + 900 - 20)
    assert budget.reserve_steps == pytest.approx(6.5 * 78)
    assert training_budget(replace(cfg, phase_passes=8), 78, 0.0).reserve_steps == \
        pytest.approx(13 * 78)
    assert training_budget(replace(cfg, time_budget_s=0.0), 78, 0.0) is None
    assert _steps_text({"steps": 2555, "planned_steps": 2555}) == "2555 steps"
    assert "of 2555" in _steps_text({"steps": 2400, "planned_steps": 2555})
    assert _steps_text({"steps": 2555}) == "2555 steps"  # a report written before the budget
    assert _steps_text({"steps": 5772, "planned_steps": 5772, "mean_input_voxels": 5646.8}) \
        == "5772 steps (sized for samples of 5,647 input voxels)"


def test_the_report_lists_figures_not_the_datasets_png_scans(tmp_path):
    names = ["data/preview/city.png", "data/2030-01-15-radar-oxford-10k/velodyne_left/1.png",
             "eval/position_error_cdf.png", "eval_random_yaw/trajectory_x.png"]
    for name in names:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    listed = [p.relative_to(tmp_path).as_posix() for p in demo_figures(tmp_path)]
    assert listed == sorted(n for n in names if "velodyne_left" not in n)


@pytest.mark.parametrize("loss, ratio, points", [
    ("trr", 0.5, "the selected (reliable) half"), ("matching", 0.5, "reliable) half"),
    ("mean", 1.0, "every point (the loss trains no reliability)"), ("trr", 1.0, "every point"),
    ("trr", 0.75, "the most reliable 75 % of the points"), ("mean", 0.5, "50 % of the points")])
def test_the_report_names_the_points_the_solver_got(loss, ratio, points):
    assert points in _solver_points({"config": {"train": {"loss": loss}}, "select_ratio": ratio})


def test_the_residual_check_reads_the_reliable_half_whatever_share_the_solver_got():
    s = dict(_summary(), select_ratio=1.0)
    s["eval"] = dict(s["eval"], median_selected_residual_m=1.6,
                     median_reliable_half_residual_m=0.9)
    check = acceptance(s)[-1]
    assert check.met and check.measured == "0.90 m" and "reliable) half" in check.name
    assert _reliable_half_text(s) == "; of the selected (reliable) half: 0.90 m"
    s["eval"]["median_reliable_half_residual_m"] = 1.1
    assert not acceptance(s)[-1].met
    # a loss without reliability has no reliable half: the solver's points are read
    s["config"] = {"train": {"loss": "mean"}}
    check = acceptance(s)[-1]
    assert check.measured == "1.60 m" and "every point" in check.name
    assert _reliable_half_text(s) == ""


def test_the_demo_gives_the_solver_every_point_unless_told():
    """The default demo's report says its solver got every point, for any loss."""
    for loss in ("trr", "mean"):
        cfg = replace(DemoConfig(), train=replace(DemoConfig().train, loss=loss))
        summary = {"config": to_dict(cfg), "select_ratio": cfg.select_ratio}
        assert _solver_points(summary).startswith("every point")


def test_the_demo_trains_the_steps_its_samples_voxels_ask_for(tmp_path):
    import json

    import numpy as np

    from leader.data.augment import AugmentConfig
    from leader.demo import demo_preprocess, train_demo_model
    from tests import scenes

    spec, root = scenes.write_tiny_nclt(tmp_path / "data")
    # 4 training scans, no copies: one batch an epoch; 2 steps at the reference, so 3 (the 1.5x
    # cap) on scans far sparser than it and round(2 x 2/3) = 1 (the 2/3 floor) on far denser
    base = DemoConfig(train=replace(DemoConfig().train, warmup_steps=0), train_steps=2,
                      augment=AugmentConfig(), reference_voxels=1e9)
    for cfg, steps in ((base, 3), (replace(base, reference_voxels=1.0), 1)):
        out = tmp_path / f"train{steps}"
        trained = train_demo_model(cfg, spec, root, out, demo_preprocess(cfg, spec),
                                   progress=False)
        assert trained.result.steps == trained.config.epochs == steps
        saved = json.loads((out / "run_config.json").read_text())["train"]
        assert saved["epochs"] == steps  # the resolved config is the one run
        voxels = [len(np.load(f)["coords"]) for f in sorted(out.glob("cache/*/*.npz"))]
        assert len(voxels) == 4 and trained.mean_voxels == pytest.approx(np.mean(voxels))
    explicit = replace(base, train=replace(base.train, epochs=2), train_steps=0)  # --epochs 2
    trained = train_demo_model(explicit, spec, root, tmp_path / "explicit",
                               demo_preprocess(explicit, spec), progress=False)
    assert trained.result.steps == 2 and trained.mean_voxels is None


def test_the_report_gives_the_best_half_and_the_errors_by_range():
    import numpy as np

    from leader.eval.evaluate import EvalReport, FrameResult
    from leader.eval.metrics import compute_metrics

    # 100 voxels ranked backwards (largest errors first), the reliable half at 5 m
    frame = FrameResult("s", 0, 0.1, 0.1, np.eye(4), 1.0,
                        scene_errors_m=np.float32(np.arange(100)[::-1]),
                        scene_ranges_m=np.float32(np.r_[np.full(50, 5.0), np.full(50, 95.0)]))
    lines = scene_error_lines(EvalReport([frame], compute_metrics([0.1], [0.1]), {}))
    assert "would give 24.50 m" in lines[0]
    assert "| 0-10 | 50.0 % | 74.50 | 100.0 % | 74.50 |" in lines
    assert "| 20-30 | 0.0 % | nan | 0.0 % | nan |" in lines
    assert "| >= 80 | 50.0 % | 24.50 | 0.0 % | nan |" in lines
