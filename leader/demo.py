"""The CPU demo, the project's main job: synthetic data -> training -> evaluation -> report.

1. generate a synthetic NCLT-format dataset (``synth`` preset, resumable);
2. train a LEADER network on its training runs (resumable);
3. relocalize every test frame, as recorded and with every scan turned by a random yaw;
4. measure how predictions change with the yaw of one scan (on and off the 16-bin grid);
5. write ``report.md`` (and JSON) with the numbers and the figures.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from leader.config import ProjectionConfig, to_dict
from leader.data.augment import AugmentConfig
from leader.data.specs import DatasetSpec
from leader.errors import ConfigError
from leader.eval.evaluate import EvalReport
from leader.eval.metrics import PoseMetrics
from leader.io import atomic_write_text
from leader.loss import get_loss
from leader.pose import RELIABLE_RATIO
from leader.preprocess import PreprocessConfig
from leader.train import CPU_RECIPE, TrainConfig, TrainResult
from leader.train.budget import TimeBudget

DEMO_RECIPE = replace(CPU_RECIPE, lr=6e-3, epochs=55, weight_decay=0.15)  # see DemoConfig.train
DEMO_PROJECTION = ProjectionConfig(voxel_size=0.3, azimuth_bins=672)  # see DemoConfig.projection
DEMO_AUGMENT = AugmentConfig(copies=3, xy_sigma_m=1.0)  # see DemoConfig.augment
DEMO_FRESH_COPIES = 0.0  # see DemoConfig.fresh_copies
DEMO_GROUND_CLEARANCE = 0.25  # see DemoConfig.ground_clearance
DEMO_TRAIN_STEPS = 4040  # see DemoConfig.train_steps
DEMO_REFERENCE_VOXELS = 8000.0  # see DemoConfig.reference_voxels


def demo_epochs(num_samples: int, batch_size: int, train_steps: int) -> int:
    """Whole epochs nearest to ``train_steps`` optimizer steps over ``num_samples`` samples."""
    per_epoch = -(-num_samples // batch_size)
    return max(1, round(train_steps / per_epoch))


def yaw_angles_deg(preprocess: PreprocessConfig) -> tuple[float, ...]:
    """The yaw study's turns: one encoder stride (on the grid), 90, 180, and three off it."""
    step = float(np.rad2deg(preprocess.phase_step_rad))
    return (step, 90.0, 180.0, 1.0, step / 2, 33.3)


@dataclass(frozen=True)
class DemoConfig:
    dataset_preset: str = "nclt-tiny"
    seed: int = 0
    # CPU_RECIPE with a higher peak lr: over the demo's 1,850 steps on the whole route, 6e-3
    # beat 3e-3 (median 1.18 / 1.68 m on the seed-0 world, 0.89 / 1.18 m on seed 1); 1e-2 did
    # better once and went unstable once (BENCHMARKS.md). The short runs on a 16-frame stretch
    # (tests, `ablate --quick`) keep 3e-3. More steps keep paying (75 epochs: 0.76 / 1.06 m
    # median against 1.18 / 1.76 m on the seed-0 world) but take ~930 s on the paper's grid; 70
    # epochs on the coarser grid below fit in 15 minutes. 80 were a wash over the three demo
    # worlds (average median 0.924 against 0.921 m). Without the ground (ground_clearance
    # below) a step takes 0.6x the time, so the demo trains 4,040 steps instead of 2,590 in
    # about the time those took: 55 epochs over one moved copy per scan, 28 over three.
    # AdamW's decoupled weight decay (0.15, on the kernels and matrices only), not the paper's
    # Adam: the test error is one of generalisation, and on worlds 0-4 the decay lowered the
    # selected-half residual on every world (by 5-28 %), the average median from 0.56 / 0.66 m
    # (two runs of Adam) to 0.50 m and the mean from 0.70 / 0.76 to 0.56 m; 0.05 did less
    # (BENCHMARKS.md, "Weight decay"). Over training seeds 20-22 on worlds 0-2 the residual
    # gain held on every world, the median's not on world 0; 0.3 was inside that spread
    # (better on three worlds of five, worse on two). An average of the weights (EMA) bought
    # nothing: the cosine's end already averages them.
    # The coordinate scale stays CPU_RECIPE's 20 m per output unit: 33 was inside the seed
    # spread over 15 pairs on worlds 0-4, 6 and oxford-tiny (lower mean error on 9, median on
    # 7, residual on 8), a gain at both seeds only on world 6; it lost world 3's and
    # oxford-tiny's 1 m residual (BENCHMARKS.md, "The coordinate scale over three training seeds").
    train: TrainConfig = DEMO_RECIPE
    # The training budget in steps, not epochs: the demo's time is set by its steps, and a
    # preset's training split may hold any number of frames. Training runs the whole epochs
    # nearest to it (27-28 on nclt-tiny's 144-150 frames with their copies, 55 on oxford-tiny's
    # 74; with the ground and 2,590 steps, 35 epochs there gave 2.22 m mean error, 70 gave
    # 1.46 m in 609 s; BENCHMARKS.md, "Worlds the recipe was never tuned on"). 0: train.epochs.
    # A slow machine runs fewer (time_budget_s below). 70 epochs (~5,100 steps) bought nothing
    # on worlds 0-2 and ran 13-15 minutes: the test error is one of generalisation, not of fit
    # (BENCHMARKS.md, "More steps, and the residual on the training frames themselves").
    train_steps: int = DEMO_TRAIN_STEPS
    # The step budget is one of compute: train_steps are for training samples of
    # reference_voxels input voxels on average (nclt-tiny worlds 0 and 1: 8,030 and 7,933), and
    # a world of sparser scans trains proportionally more steps (denser: fewer), the scale kept
    # within step_scale_limits. A step's time is proportional to its voxels (19-21 us per
    # voxel of a scan on worlds 0-4), so every world trains about as long, and the worlds that
    # finished early get the steps they lacked: world 4 (5,647 voxels, training drives over
    # 150 x 150 m, its loss still falling) went from 0.78 to 0.49 m median error at 1.44x the
    # steps, world 3 and oxford-tiny now meet the 1 m residual; world 2 lost 0.03 m of median
    # (BENCHMARKS.md, "Steps by voxels"). Worlds 0 and 1 keep their epochs, bit for bit.
    reference_voxels: float = DEMO_REFERENCE_VOXELS
    step_scale_limits: tuple[float, float] = (2 / 3, 1.5)
    # A coarser grid than the paper's (0.3 m and 672 azimuth bins, not 0.2 m and 1,024): 0.62x
    # the voxels, a 1.4x faster step, so 70 epochs cost what 50 cost. Over training seeds 20
    # and 22 on worlds 0-2 it cut the mean median error from 1.01 to 0.93 m, the mean error
    # from 1.31 to 1.13 m, the mean orientation from 1.54 to 1.18 deg (<= 2 deg on every run)
    # and the selected-half residual by ~40 % (BENCHMARKS.md). The paper's grid:
    # ``leader demo --voxel-size 0.2 --azimuth-bins 1024 --epochs 50``. The range stays the
    # paper's 100 m: over twelve runs of worlds 0-2, 5 and 6 at training seeds 20-22, 60 m
    # (``--max-range 60``) left the median level (0.383 -> 0.392 m) and raised the mean error
    # (0.426 -> 0.470 m) and the orientation error (0.75 -> 0.93 deg; BENCHMARKS.md, "A 60 m
    # range").
    projection: ProjectionConfig = field(default_factory=lambda: DEMO_PROJECTION)
    # Three moved copies of each training scan (sensor moved ~1 m, turned): the encoder's
    # features are what fail on frames driven 0.5-2 m beside the training drives (a refitted
    # head does not help, BENCHMARKS.md), and one copy at an equal step count cut the average
    # median error over two training seeds on worlds 0-2 from 0.93 to 0.84 m (better on 4 of 6
    # runs). At the same 4,040 steps (28 epochs over four views of each scan instead of 55 over
    # two), three copies against one over training seeds 20-22 on worlds 0-2 lowered the
    # selected-half residual, the mean error and the spread over seeds (BENCHMARKS.md, "Three
    # copies"); on the earlier, shorter recipe (15 epochs) three had cost more passes over each
    # recorded scan than they bought. On worlds 3, 4 and oxford-tiny, not used to choose them,
    # three copies lowered the median, the mean and the residual too (BENCHMARKS.md). Six
    # (16 epochs over seven views) were inside the seed spread on worlds 0-2 (average median
    # over four paired runs 0.442 against 0.466 m, residual 1.31 against 1.36 m; world 2
    # worse) and took 80-110 s longer, 914 s on world 1: the demo keeps three.
    # The copies move N(0, 1 m) horizontally, not AugmentConfig's 0.5 m: the test drives pass
    # 0.5-2.5 m beside the training drives and the relocalized poses lean towards the training
    # scans. Over nine
    # runs on worlds 0-2 (training seeds 20 and 21, and the demo itself) the wider copies cut
    # the average median from 0.89 to 0.81 m, the mean from 1.01 to 0.92 m and the residual
    # from 2.58 to 2.40 m, each better on 7 of 9 runs (BENCHMARKS.md). N(0, 1.5 m) was worse
    # on worlds 0 and 2 (average median 0.554 against 0.495 m over two draws of 1 m).
    augment: AugmentConfig = field(default_factory=lambda: DEMO_AUGMENT)
    # Chance that a training sample is replaced, in an epoch, by a moved copy drawn for that
    # epoch (DataConfig.fresh_copy_prob), preprocessed by one DataLoader worker beside the step.
    # 0.5 lowered the mean error by 10 % and the residual by 15 % over five runs on worlds 0-2,
    # the median by 3 %. But on 2 cores it makes training 1.9-2.7x longer (BENCHMARKS.md), so
    # it is off by default.
    fresh_copies: float = DEMO_FRESH_COPIES
    # Points at most this high above the fitted ground are dropped (PreprocessConfig.
    # ground_clearance; None keeps them, as the paper does): a moved copy's ground rings are off
    # centre by exactly its move, a shortcut no real scan has, and the ground is 57 % of the
    # voxels. At equal steps the cut lowered the median error on worlds 0-2 from 0.84 / 1.17 /
    # 0.45 m to 0.67 / 1.00 / 0.28 m, in 0.6x the step time; in the convergence test's setting
    # the held-out mean error from 0.82 to 0.52 m over six runs (BENCHMARKS.md).
    ground_clearance: float | None = DEMO_GROUND_CLEARANCE
    center_mode: str = "mean"
    every_test: int = 1
    # Encoder passes per scan at test time, turned by 0, 1/K, .. of the 5.625 deg stride and
    # pooled (InferenceConfig.phase_passes): measured on seed 0, K = 4 cuts the median error
    # from 1.21 m to 0.93 m for 3x the inference time (BENCHMARKS.md).
    phase_passes: int = 4
    # Fraction of the most reliable points the solver gets (eq. selection; the paper: half).
    # The demo gives it every point: over nine paired runs on worlds 0-2 (training seeds
    # 20-22) every point gave the lower mean error on eight and the lower median on eight
    # (averages 0.449 -> 0.401 m mean, 0.408 -> 0.360 m median), and since SC2-PCR's count
    # product runs as a float32 GEMM it costs ~40 ms a frame (BENCHMARKS.md, "Pose solvers"
    # and "Every point to the solver: the demo's default").
    select_ratio: float = 1.0
    # Wall-clock budget of the whole demo, s (0: none). Training ends early, its cosine with
    # it, when the rest would not fit (leader.train.budget): by the budget less a margin, and
    # less the evaluations' time, counted in training steps of the measured speed. On the
    # 2-core AMD EPYC machine the demo takes 570-750 s and the budget does not bind; on a
    # slower Intel Xeon of the same size it took 889 s on seed 0 and would have taken ~1,200 s
    # on seed 1 without it (BENCHMARKS.md).
    time_budget_s: float = 900.0
    time_margin_s: float = 20.0
    # Training steps' worth of time kept per test frame for both evaluations and the yaw
    # study, at 4 phase passes (scaled by phase_passes / 4): they took the time of 3.0-6.2
    # steps per frame on the two machine kinds (BENCHMARKS.md).
    eval_steps_per_frame: float = 6.5

    def __post_init__(self) -> None:
        low, high = self.step_scale_limits
        if not (self.reference_voxels > 0 and 0 < low <= 1 <= high):
            raise ConfigError("demo: expected reference_voxels > 0 and step_scale_limits "
                              f"(low, high) with 0 < low <= 1 <= high, got "
                              f"{self.reference_voxels}, {self.step_scale_limits}")


def demo_preprocess(cfg: DemoConfig, spec: DatasetSpec) -> PreprocessConfig:
    """The dataset's preprocessing on the demo's grid, with the demo's ground cut."""
    from leader.data.learning import preprocess_config_for

    return preprocess_config_for(spec, projection=cfg.projection,
                                 ground_clearance=cfg.ground_clearance)


def training_budget(cfg: DemoConfig, test_frames: int, start: float) -> TimeBudget | None:
    """The budget of the demo's training (started at ``start`` on perf_counter), or None."""
    if not cfg.time_budget_s:
        return None
    return TimeBudget(start + cfg.time_budget_s - cfg.time_margin_s, time.perf_counter,
                      cfg.eval_steps_per_frame * test_frames * cfg.phase_passes / 4)


def _generate(cfg: DemoConfig, root: Path) -> tuple[dict[str, int], DatasetSpec]:
    """Write the preset's world into ``root``; return its sequences and the spec that reads it."""
    from synth.output.generate import generate, make_config

    synth_cfg = make_config(cfg.dataset_preset, cfg.seed)
    report = generate(synth_cfg, root, preview=True)
    return report.sequences, synth_cfg.preset.load_spec()


def _metrics_rows(metrics: dict[str, PoseMetrics]) -> list[str]:
    rows = ["| sequence | frames | mean m | median m | mean deg | median deg | < 0.5 m | < 1 m "
            "| failures |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, m in metrics.items():
        rows.append(f"| {name} | {m.frames} | {m.mean_translation_m:.3f} | "
                    f"{m.median_translation_m:.3f} | {m.mean_rotation_deg:.2f} | "
                    f"{m.median_rotation_deg:.2f} | {100 * m.within_m['0.5']:.1f} % | "
                    f"{100 * m.within_m['1']:.1f} % | {m.failures} |")
    return rows


def run_demo(out_dir: str | Path, cfg: DemoConfig = DemoConfig(), progress: bool = True
             ) -> dict:
    """Run every step into ``out_dir`` (each resumes from what is already there)."""
    from leader.data.sequence import split_frames
    from leader.eval.workflow import EvalConfig, evaluate_checkpoint
    from leader.eval.yaw import yaw_study
    from leader.relocalizer import InferenceConfig, Relocalizer

    out = Path(out_dir)
    t0 = time.perf_counter()
    root = out / "data"
    sequences, spec = _generate(cfg, root)  # an Oxford-layout preset is read as Oxford
    t1 = time.perf_counter()
    preprocess = demo_preprocess(cfg, spec)
    budget = training_budget(cfg, len(split_frames(spec, root, "test", cfg.every_test)), t0)
    trained = train_demo_model(cfg, spec, root, out / "train", preprocess, budget=budget,
                               progress=progress)
    result = trained.result
    t2 = time.perf_counter()
    select_ratio = cfg.select_ratio
    evaluation = EvalConfig(every=cfg.every_test, phase_passes=cfg.phase_passes,
                            select_ratio=select_ratio)
    normal = evaluate_checkpoint(result.checkpoint, spec, root, out / "eval", evaluation,
                                 progress)
    turned = evaluate_checkpoint(result.checkpoint, spec, root, out / "eval_random_yaw",
                                 replace(evaluation, yaw="random"), progress)
    t3 = time.perf_counter()
    frame = split_frames(spec, root, "test")[0]
    scan = spec.read_scan(frame.path)
    xyzi = np.column_stack([scan.points, scan.intensity]).astype(np.float64)
    reloc = Relocalizer.from_checkpoint(
        result.checkpoint, inference=InferenceConfig(phase_passes=cfg.phase_passes,
                                                     select_ratio=select_ratio))
    angles_deg = yaw_angles_deg(preprocess)
    yaw_rows = yaw_study(reloc, xyzi, angles_deg, frame.pose_44)
    summary = {
        "config": to_dict(cfg), "sequences": sequences,
        "train": {"steps": result.steps, "planned_steps": result.planned_steps,
                  "epochs": trained.config.epochs,
                  "mean_input_voxels": trained.mean_voxels,
                  "first_loss": result.losses[0],
                  "last_loss": result.losses[-1]},
        "select_ratio": select_ratio, "eval": normal.as_dict(), "eval_random_yaw": turned.as_dict(),
        "yaw_study": [r.as_dict() for r in yaw_rows], "yaw_grid_deg": angles_deg[0],
        "seconds": {"generate": t1 - t0, "train": t2 - t1, "evaluate": t3 - t2,
                    "total": time.perf_counter() - t0},
    }
    atomic_write_text(out / "report.json", json.dumps(summary, indent=2))
    atomic_write_text(out / "report.md", _report_md(summary, normal, turned, yaw_rows, out))
    return summary


def _steps_text(train: dict) -> str:
    planned = train.get("planned_steps", train["steps"])
    notes = []
    if train.get("mean_input_voxels") is not None:
        notes.append(f"sized for samples of {train['mean_input_voxels']:,.0f} input voxels")
    if train["steps"] < planned:
        notes.append(f"of {planned}: the rest did not fit the time budget")
    return f"{train['steps']} steps" + (f" ({'; '.join(notes)})" if notes else "")


@dataclass(frozen=True)
class DemoTraining:
    """A trained demo model, the configuration it ran and the voxels that sized it."""

    result: TrainResult
    config: TrainConfig
    mean_voxels: float | None  # input voxels of a training sample, on average (None: epochs
    # given, nothing sized)


def train_demo_model(cfg: DemoConfig, spec: DatasetSpec, root: Path, out_dir: Path,
                     preprocess: PreprocessConfig, *, budget: TimeBudget | None = None,
                     progress: bool = True) -> DemoTraining:
    """Train the demo's recipe on the training split of ``root``, its steps sized by the
    prepared samples' voxels (DemoConfig.reference_voxels)."""
    from leader.data.stream import LoaderConfig
    from leader.train.workflow import DataConfig, mean_input_voxels, train_on_dataset

    data = DataConfig(center_mode=cfg.center_mode, augment=cfg.augment,
                      fresh_copy_prob=cfg.fresh_copies)
    sized: dict = {"voxels": None, "config": cfg.train}

    def plan(samples) -> TrainConfig:
        if cfg.train_steps:
            sized["voxels"] = mean_input_voxels(samples)
            sized["config"] = _train_config(cfg, len(samples), sized["voxels"])
        return sized["config"]

    # one worker: the training step already uses both cores of the machine the demo targets
    result = train_on_dataset(spec, root, out_dir, cfg.train, data, preprocess,
                              progress=progress, loader=LoaderConfig(workers=1), budget=budget,
                              plan=plan)
    return DemoTraining(result, sized["config"], sized["voxels"])


def demo_steps(cfg: DemoConfig, mean_voxels: float) -> int:
    """cfg.train_steps scaled to samples of ``mean_voxels`` input voxels (reference_voxels)."""
    low, high = cfg.step_scale_limits
    scale = min(max(cfg.reference_voxels / mean_voxels, low), high)
    return round(cfg.train_steps * scale)


def _train_config(cfg: DemoConfig, num_samples: int, mean_voxels: float) -> TrainConfig:
    """cfg.train with the epochs of its step budget over ``num_samples`` samples of
    ``mean_voxels`` input voxels on average (scans and their copies)."""
    if not cfg.train_steps:
        return cfg.train
    return replace(cfg.train, epochs=demo_epochs(num_samples, cfg.train.batch_size,
                                                 demo_steps(cfg, mean_voxels)))


@dataclass(frozen=True)
class Check:
    name: str
    target: str
    measured: str
    met: bool


def acceptance(s: dict) -> list[Check]:
    """The demo's acceptance checks, read from its summary (``report.json``)."""
    ev, turned = s["eval"]["overall"], s["eval_random_yaw"]["overall"]
    dm = abs(turned["mean_translation_m"] / ev["mean_translation_m"] - 1)
    dr = abs(turned["mean_rotation_deg"] / ev["mean_rotation_deg"] - 1)
    yaw_m = max(r["pose_translation_change_m"] for r in s["yaw_study"])
    yaw_deg = max(r["pose_rotation_change_deg"] for r in s["yaw_study"])
    residual_of, residual = acceptance_residual(s)
    total = s["seconds"]["total"]
    return [
        Check("wall time, all steps", "<= 900 s", f"{total:.0f} s", total <= 900),
        Check("median position error", "<= 0.5 m", f"{ev['median_translation_m']:.3f} m",
              ev["median_translation_m"] <= 0.5),
        Check("mean orientation error", "<= 2 deg", f"{ev['mean_rotation_deg']:.2f} deg",
              ev["mean_rotation_deg"] <= 2.0),
        Check("frames under 0.5 m", ">= 50 %", f"{100 * ev['within_m']['0.5']:.1f} %",
              ev["within_m"]["0.5"] >= 0.5),
        Check("random yaw: change of the mean errors", "<= 10 %",
              f"{100 * dm:.1f} % / {100 * dr:.1f} %", max(dm, dr) <= 0.1),
        Check("yaw study: largest pose change", "<= 0.25 m / 0.5 deg",
              f"{yaw_m:.2e} m / {yaw_deg:.2e} deg", yaw_m <= 0.25 and yaw_deg <= 0.5),
        Check(f"median residual of {residual_of}", "<= 1 m", f"{residual:.2f} m",
              bool(residual <= 1.0)),
    ]


def acceptance_residual(s: dict) -> tuple[str, float]:
    """(whose, m): the residual the acceptance reads. Issue 7 asks it of the reliable half,
    whichever share the solver got; a loss that trains no reliability has no reliable half, so
    it is that of the solver's points."""
    ev = s["eval"]
    if get_loss(s["config"]["train"]["loss"]).trains_reliability:
        return "the selected (reliable) half", ev["median_reliable_half_residual_m"]
    return _solver_points(s), ev["median_selected_residual_m"]


def _solver_points(s: dict) -> str:
    """What the solver got: the reliable half, another fraction, or every point."""
    trained = get_loss(s["config"]["train"]["loss"]).trains_reliability
    ratio = s["select_ratio"]
    if ratio >= 1.0:
        return "every point" + ("" if trained else " (the loss trains no reliability)")
    if not trained:
        return f"{100 * ratio:g} % of the points (the loss trains no reliability to rank them)"
    if ratio == RELIABLE_RATIO:
        return "the selected (reliable) half"
    return f"the most reliable {100 * ratio:g} % of the points"


def _reliable_half_text(s: dict) -> str:
    """The reliable half's residual too, where the solver got another share of the points."""
    whose, residual = acceptance_residual(s)
    if whose == _solver_points(s):
        return ""
    return f"; of {whose}: {residual:.2f} m"


def _report_md(s: dict, normal, turned, yaw_rows, out: Path) -> str:
    secs = s["seconds"]
    lines = [
        "# LEADER CPU demo", "",
        f"Synthetic dataset `{s['config']['dataset_preset']}` (seed {s['config']['seed']}): "
        + ", ".join(f"{k}: {v} frames" for k, v in s["sequences"].items()) + ".",
        f"Training: {_steps_text(s['train'])} of the `{s['config']['train']['preset']}` "
        f"network, {s['config']['train']['loss']} loss {s['train']['first_loss']:.2f} -> "
        f"{s['train']['last_loss']:.2f}.",
        f"Time: generate {secs['generate']:.0f} s, train {secs['train']:.0f} s, evaluate "
        f"{secs['evaluate']:.0f} s.", "",
        "## Relocalization on the test runs", "",
        *_metrics_rows(normal.per_sequence | {"all": normal.overall}), "",
        f"Median scene-coordinate residual of {_solver_points(s)}, median over frames: "
        f"{normal.median_selected_residual_m:.2f} m" + _reliable_half_text(s) + ".", "",
        *scene_error_lines(normal),
        "## The same scans, each turned by a random yaw", "",
        *_metrics_rows(turned.per_sequence | {"all": turned.overall}), "",
        "## Yaw study on one test scan", "",
        "The scan is phase-aligned before voxelization (its canonical azimuth is turned onto "
        f"the {s['yaw_grid_deg']:g} deg "
        "encoder grid), so every turn, on or off the grid, should be an exact "
        "symmetry of the pose; measured here against the exactly rotated pose.", "",
        "| yaw deg | pose change m | pose change deg | residual median m | p90 m | "
        "un-turned median m | solver's points median m |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        *[f"| {r.angle_deg:g} | {r.pose_translation_change_m:.2e} | "
          f"{r.pose_rotation_change_deg:.2e} | {r.residual_median_m:.3f} | "
          f"{r.residual_p90_m:.3f} | {r.base_residual_median_m:.3f} | "
          f"{r.selected_residual_median_m:.3f} |" for r in yaw_rows], "",
        "## Acceptance (issue 7)", "",
        "| check | target | measured | met |", "| --- | ---: | ---: | :---: |",
        *[f"| {c.name} | {c.target} | {c.measured} | {'yes' if c.met else 'no'} |"
          for c in acceptance(s)], "",
        "Figures: " + ", ".join(f"`{p.relative_to(out)}`" for p in demo_figures(out)), "",
    ]
    return "\n".join(lines)


def scene_error_lines(report: EvalReport) -> list[str]:
    """Markdown: the residual a perfect ranking would give, and the errors by range."""
    return [
        "A perfect reliability ranking (each frame's half of lowest errors) would give "
        f"{report.median_best_half_residual_m:.2f} m. Scene-coordinate errors by the voxels' "
        "horizontal range from the sensor, over every frame:", "",
        "| range m | voxels | median m | in the reliable half | its median m |",
        "| --- | ---: | ---: | ---: | ---: |",
        *[f"| {b.label} | {100 * b.share:.1f} % | {b.median_m:.2f} | "
          f"{100 * b.reliable_share:.1f} % | {b.reliable_median_m:.2f} |"
          for b in report.scene_error_by_range], ""]


def demo_figures(out: Path) -> list[Path]:
    """The PNG figures of a demo run: the world's previews and the evaluations' plots, not the
    dataset's own files (Oxford's raw scans are PNG images too)."""
    data = out / "data"
    return sorted(p for p in out.glob("**/*.png")
                  if not p.is_relative_to(data) or p.is_relative_to(data / "preview"))
