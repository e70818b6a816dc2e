"""The ``leader`` command line: a typer app with one subcommand per task.

Each command builds config dataclasses from its options, calls the library, and prints a rich
table; heavy imports happen inside the commands so that ``leader --help`` stays fast.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from leader.errors import LeaderError
from synth.cli import synth_command, synth_presets_command

app = typer.Typer(
    name="leader",
    help="LEADER LiDAR relocalization: dataset checks, synthetic data, training, evaluation.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="rich",
)
console = Console(stderr=True)
app.command("synth")(synth_command)
app.command("synth-presets")(synth_presets_command)

# Choices as enums, so typer rejects a typo with the list of valid values before any work
# starts; tests/test_cli.py checks that each equals the library registry it mirrors (kept
# literal here so that `leader --help` does not import torch).
def _choices(name: str, *values: str) -> type[Enum]:
    """A str Enum whose members are named by their values (what typer lists in --help)."""
    return Enum(name, {v: v for v in values}, type=str)


Preset = _choices("Preset", "full", "tiny")
Loss = _choices("Loss", "trr", "mean", "matching")
Schedule = _choices("Schedule", "step", "cosine")
Center = _choices("Center", "public", "mean")
Rectifier = _choices("Rectifier", "patchwork", "height", "none")
Solver = _choices("Solver", "sc2pcr", "ransac")
Split = _choices("Split", "train", "test")
Precision = _choices("Precision", "fp32", "bf16", "fp64")


def _device(name: str) -> str:
    """Callback: the device must exist on this machine (clear error, no CUDA traceback)."""
    from leader.device import resolve_device
    from leader.errors import ConfigError

    try:
        resolve_device(name)
    except ConfigError as err:
        raise typer.BadParameter(str(err)) from err
    return name


def _val_split(value: str) -> str:
    """Callback: a split name or '' (no validation pass)."""
    if value not in ("", *(member.value for member in Split)):
        raise typer.BadParameter(f"{value!r} is not one of 'train', 'test' or ''")
    return value


def _positive(value: float) -> float:
    """Callback: a finite number > 0."""
    if not (value > 0 and value != float("inf")):
        raise typer.BadParameter(f"expected a finite number > 0, got {value}")
    return value


def _azimuth_bins(value: int) -> int:
    """Callback: azimuth bins the phase alignment can use (a multiple of its 16 bins)."""
    from leader.preprocess import PreprocessConfig

    phase_bins = PreprocessConfig.phase_bins
    if value < phase_bins or value % phase_bins:
        raise typer.BadParameter(f"expected a multiple of phase_bins={phase_bins}, got {value}")
    return value


def _fraction(value: float) -> float:
    """Callback: a number in (0, 1]."""
    if not 0 < value <= 1:
        raise typer.BadParameter(f"expected a number in (0, 1], got {value}")
    return value


def _yaw(value: str) -> str:
    from leader.errors import ConfigError
    from leader.eval.workflow import parse_yaw

    try:
        return parse_yaw(value)
    except ConfigError as err:
        raise typer.BadParameter(str(err)) from err


DatasetOpt = Annotated[str, typer.Option(help="Dataset spec name (datasets/*.toml) or path.")]
RootOpt = Annotated[Path, typer.Option(help="Dataset root folder.", exists=True,
                                       file_okay=False)]
DeviceOpt = Annotated[str, typer.Option(help="Torch device: cpu | cuda | cuda:N.",
                                        callback=_device)]


@app.command()
def info() -> None:
    """Show versions, the torch device, and the presets that exist."""
    import torch

    from leader import __version__
    from leader.data.specs import REGISTRY
    from leader.model.network import PRESETS

    console.print(f"leader {__version__}, torch {torch.__version__}, "
                  f"cuda available: {torch.cuda.is_available()}")
    console.print("model presets: " + ", ".join(sorted(PRESETS)))
    console.print("datasets: " + ", ".join(sorted(REGISTRY)))


@app.command("check")
def check_command(
    root: Annotated[Path, typer.Argument(help="Dataset root folder.", exists=True,
                                         file_okay=False)],
    dataset: DatasetOpt,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write every finding as JSON.",
                                                  dir_okay=False)] = None,
    plot: Annotated[Path | None, typer.Option(
        help="Write a PNG of the trajectories by split, flagged frames marked.",
        dir_okay=False)] = None,
    deep: Annotated[bool, typer.Option(
        help="Parse every scan and the raw pose / packet files (default: sizes, a sample).")
                    ] = False,
    max_test_distance: Annotated[float, typer.Option(
        help="Flag test frames farther than this (m) from every training pose.",
        callback=_positive)] = 5.0,
    ground_truth_only: Annotated[bool, typer.Option(
        help="A copy without scans (e.g. the SGLoc ground-truth release).")] = False,
    sequence: Annotated[list[str] | None, typer.Option(
        help="Check these sequences (repeat; default: the split files').")] = None,
    ground_scans: Annotated[int, typer.Option(
        min=0, help="Scans per sequence whose ground plane is fitted, as training will: "
        "catches a spec whose [rectification] sensor_up does not match the files (0: none).")
                            ] = 5,
    show_info: Annotated[bool, typer.Option(help="List the statistics lines too.")] = False,
    progress: Annotated[bool, typer.Option(help="Progress bar.")] = True,
) -> None:
    """Validate a dataset copy against its spec; exit 1 on errors (warnings are listed)."""
    from leader.check import CheckConfig, run_check
    from leader.check.plot import plot_check
    from leader.check.render import print_check_report
    from leader.data.specs import load_spec

    config = CheckConfig(deep=deep, ground_truth_only=ground_truth_only,
                         sequences=tuple(sequence or ()),
                         max_test_distance_m=max_test_distance, ground_scans=ground_scans,
                         progress=progress)
    report = run_check(load_spec(dataset), root, config)
    print_check_report(report, Console(), show_info)
    if json_out is not None:
        report.write_json(json_out)
        console.print(f"findings: {json_out}")
    if plot is not None:
        plot_check(report, plot)
        console.print(f"trajectories: {plot}")
    if not report.ok:
        raise typer.Exit(1)


@app.command("train")
def train_command(
    dataset: DatasetOpt,
    root: RootOpt,
    out: Annotated[Path, typer.Option(help="Run folder (resumes when it holds a state).")],
    preset: Annotated[Preset, typer.Option(help="Model preset.")] = Preset.full,
    loss: Annotated[Loss, typer.Option(help="Training loss.")] = Loss.trr,
    epochs: Annotated[int, typer.Option(min=1)] = 50,
    batch_size: Annotated[int, typer.Option(min=1)] = 25,
    lr: Annotated[float, typer.Option(callback=_positive)] = 1e-3,
    lr_gamma: Annotated[float, typer.Option(help="Per-epoch decay (schedule step).",
                                            callback=_fraction)] = 0.9,
    schedule: Annotated[Schedule, typer.Option(help="step (paper) | cosine (warm-up + cosine).")
                        ] = Schedule.step,
    warmup_steps: Annotated[int, typer.Option(help="Warm-up steps (schedule cosine).",
                                              min=0)] = 0,
    grad_clip: Annotated[float, typer.Option(
        help="Scale gradients down to this global L2 norm (0: no clipping).", min=0.0)] = 0.0,
    weight_decay: Annotated[float, typer.Option(
        help="AdamW's decoupled weight decay of the kernels and matrices (0: Adam, the "
             "paper's).", min=0.0)] = 0.0,
    dropout: Annotated[float, typer.Option(
        help="Dropout between the two convolutions of every encoder residual block, in "
             "training only (0: none, the paper's).", min=0.0, max=0.99)] = 0.0,
    seed: int = 20,
    max_steps: Annotated[int, typer.Option(help="Stop after this many steps (0: no cap).",
                                           min=0)] = 0,
    time_budget: Annotated[float, typer.Option(
        help="End within this many minutes from the start, preprocessing included; a cosine "
             "schedule then ends with it (0: no budget).", min=0.0)] = 0.0,
    every: Annotated[int, typer.Option(help="Use every n-th training frame.", min=1)] = 1,
    coordinate_scale: Annotated[float, typer.Option(help="Metres per network unit.",
                                                    callback=_positive)] = 1.0,
    center: Annotated[Center, typer.Option(help="Scene centre.")] = Center.public,
    rectifier: Annotated[Rectifier, typer.Option(
        help="Ground rectifier: patchwork levels the scan and sets the ground's height (the "
             "paper's), height only sets the height, none does neither.")
    ] = Rectifier.patchwork,
    voxel_size: Annotated[float, typer.Option(
        help="Voxel size delta, m (paper: 0.2).", callback=_positive)] = 0.2,
    azimuth_bins: Annotated[int, typer.Option(
        help="Azimuth bins L_x (paper: 1024), a multiple of the 16-bin phase step.",
        callback=_azimuth_bins)] = 1024,
    max_range: Annotated[float, typer.Option(
        help="Points at least this far from the sensor are dropped, m (paper: 100).",
        callback=_positive)] = 100.0,
    ground_clearance: Annotated[float | None, typer.Option(
        help="Drop the points at most this many m above the fitted ground (default: keep "
             "every point, as the paper does; the demo's is 0.25).", show_default=False)
    ] = None,
    augment_copies: Annotated[int, typer.Option(
        help="Copies of each scan from a sensor turned by a random yaw and moved a little "
             "(--augment-xy-sigma, --augment-z-sigma).", min=0)] = 0,
    augment_xy_sigma: Annotated[float, typer.Option(  # defaults: AugmentConfig's
        help="Std of a copy's horizontal sensor offset, m.", min=0.0)] = 0.5,
    augment_z_sigma: Annotated[float, typer.Option(
        help="Std of a copy's sensor height offset, m.", min=0.0)] = 0.1,
    device: DeviceOpt = "cpu",
    precision: Annotated[Precision, typer.Option(
        help="fp32 | bf16 (autocast, for CUDA) | fp64.")] = Precision.fp32,
    stream: Annotated[bool, typer.Option(
        help="Stream the preprocessing cache with DataLoader workers (memory flat in the "
             "dataset size) instead of holding every scan.")] = False,
    workers: Annotated[int, typer.Option(
        help="DataLoader workers (--stream, --fresh-copies).", min=0)] = 2,
    cache_workers: Annotated[int, typer.Option(
        help="Processes that write the preprocessing cache.", min=1)] = 1,
    compress: Annotated[bool, typer.Option(help="Zip-compress the cache files.")] = False,
    fresh_copies: Annotated[float, typer.Option(
        help="Chance a scan is replaced by a new moved copy each epoch, drawn by the "
             "DataLoader workers.",
        min=0.0, max=1.0)] = 0.0,
    val_split: Annotated[str, typer.Option(
        help="Split validated after every epoch: train | test | '' for none.",
        callback=_val_split)] = "test",
    val_every: Annotated[int, typer.Option(help="Validate every n-th frame of it.", min=1)] = 10,
    force: Annotated[bool, typer.Option(
        help="Resume even when the saved configuration differs.")] = False,
) -> None:
    """Train LEADER on the training split of a dataset (paper defaults).

    Under torchrun (torchrun --nproc-per-node N -m leader train ...) every process trains its
    share of each batch: gloo on CPU, nccl on CUDA.
    """

    from leader.config import ProjectionConfig
    from leader.data.augment import AugmentConfig
    from leader.data.learning import preprocess_config_for
    from leader.data.specs import load_spec
    from leader.data.stream import LoaderConfig
    from leader.train import TrainConfig
    from leader.train.budget import TimeBudget
    from leader.train.distributed import distributed_session
    from leader.train.workflow import DataConfig, train_on_dataset

    budget = TimeBudget.from_now(60 * time_budget) if time_budget else None
    spec = load_spec(dataset)
    config = TrainConfig(preset=preset.value, loss=loss.value, epochs=epochs,
                         batch_size=batch_size, lr=lr, lr_gamma=lr_gamma,
                         schedule=schedule.value, warmup_steps=warmup_steps, seed=seed,
                         coordinate_scale=coordinate_scale, device=device, max_steps=max_steps,
                         precision=precision.value, grad_clip=grad_clip,
                         weight_decay=weight_decay, dropout=dropout)
    pre = preprocess_config_for(spec, rectifier=rectifier.value, projection=ProjectionConfig(
        voxel_size=voxel_size, azimuth_bins=azimuth_bins, max_range=max_range),
        ground_clearance=ground_clearance)
    data = DataConfig(every=every, center_mode=center.value,
                      augment=AugmentConfig(copies=augment_copies, xy_sigma_m=augment_xy_sigma,
                                            z_sigma_m=augment_z_sigma), stream=stream,
                      cache_workers=cache_workers, compress=compress,
                      fresh_copy_prob=fresh_copies, val_split=val_split, val_every=val_every)
    with distributed_session(device) as ctx:
        result = train_on_dataset(spec, root, out, config, data, pre, progress=ctx.main,
                                  loader=LoaderConfig(workers=workers), force=force,
                                  budget=budget)
    if ctx.main:
        console.print(f"trained {result.steps} steps (of {result.planned_steps} planned), "
                      f"last loss {result.losses[-1]:.3f}; "
                      f"checkpoint: {result.checkpoint}")


@app.command("eval")
def eval_command(
    checkpoint: Annotated[Path, typer.Option(help="model.pt written by `leader train`.",
                                             exists=True, dir_okay=False)],
    dataset: DatasetOpt,
    root: RootOpt,
    out: Annotated[Path | None, typer.Option(help="Write errors.csv, summary, plots.")] = None,
    split: Annotated[Split, typer.Option(help="Split to evaluate.")] = Split.test,
    every: Annotated[int, typer.Option(help="Use every n-th frame.", min=1)] = 1,
    limit: Annotated[int, typer.Option(help="At most this many frames (0: all).", min=0)] = 0,
    solver: Annotated[Solver, typer.Option(help="Pose solver.")] = Solver.sc2pcr,
    yaw: Annotated[str, typer.Option(help="Turn scans: none | random | <degrees>.",
                                     callback=_yaw)] = "none",
    seed: int = 0,
    phase_passes: Annotated[int, typer.Option(
        help="Encode each scan at K sub-grid phase offsets and solve once on the pooled "
             "correspondences (K x the network time).", min=1)] = 1,
    device: DeviceOpt = "cpu",
    select_ratio: Annotated[float, typer.Option(
        help="Fraction of the most reliable points the solver gets (eq. selection); 1.0 "
             "turns TRR at test off.", callback=_fraction)] = 0.5,
) -> None:
    """Relocalize every frame of a split and report the pose errors."""
    from leader.data.specs import load_spec
    from leader.eval.workflow import EvalConfig, evaluate_checkpoint

    config = EvalConfig(split.value, every, limit, solver.value, yaw, seed, phase_passes,
                        device, select_ratio)
    report = evaluate_checkpoint(checkpoint, load_spec(dataset), root, out, config)
    print_report(report.per_sequence | {"all": report.overall})


@app.command("ablate")
def ablate_command(
    dataset: DatasetOpt,
    root: RootOpt,
    out: Annotated[Path, typer.Option(help="Output folder (runs, evaluations and tables are "
                                           "reused when present).")],
    study: Annotated[list[str] | None, typer.Option(
        help="Study to run (repeatable): table3 | s4 | table5 | s1 | s3; default all.")
    ] = None,
    quick: Annotated[bool, typer.Option(
        help="2-CPU setting: tiny network, 192 steps on a 16-frame stretch (+3 moved "
             "copies), the test frames along it.")] = False,
    train_sequence: Annotated[str, typer.Option(
        help="--quick: the sequence of the training stretch (default: the first).")] = "",
    first: Annotated[int, typer.Option(
        help="--quick: first frame of the stretch (default: the one most test frames pass "
             "along).")] = -1,
    device: DeviceOpt = "cpu",
    seed: Annotated[int, typer.Option(help="Seed of the random perturbations.")] = 0,
) -> None:
    """The paper's ablation and robustness tables (Table 3, 5, S1, S3, S4) on a dataset."""
    from dataclasses import replace

    from leader.data.specs import load_spec
    from leader.eval.ablate import FULL, QUICK, run_ablation
    from leader.eval.ablate.setting import with_overrides

    setting = replace(with_overrides(QUICK if quick else FULL, device=device), seed=seed,
                      train_sequence=train_sequence, first=first)
    result = run_ablation(load_spec(dataset), root, out, setting, study or ())
    for table in result.tables:
        Console().print(table.rich())
        for note in table.notes:
            Console().print(f"[dim]{note}[/]")
    console.print(f"tables: {out / 'ablation.md'}, numbers: {out / 'ablation.json'} "
                  f"({result.seconds['total']:.0f} s)")


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="Output folder (every step resumes).")] = Path(
        "runs/demo"),
    preset: Annotated[str, typer.Option(
        help="Synthetic dataset preset (`leader synth-presets`), read in its own layout.")
    ] = "nclt-tiny",
    seed: Annotated[int, typer.Option(help="Seed of the synthetic world (city, drives).")] = 0,
    train_seed: Annotated[int | None, typer.Option(
        help="Seed of the training run: initial weights and batch order "
             "(default: the demo's 20). Vary it to measure the spread of a result.",
        show_default=False)] = None,
    epochs: Annotated[int | None, typer.Option(
        help="Training epochs of the tiny network (default: the whole epochs nearest to "
             "the demo's 4,040 steps for samples of 8,000 input voxels, scaled by the "
             "training samples' own, at most 1.5x: 27-39 on nclt-tiny worlds 0-4).",
        min=1, show_default=False)] = None,
    voxel_size: Annotated[float | None, typer.Option(
        help="Voxel size, m (default: the demo's 0.3; the paper's is 0.2).",
        callback=lambda v: v if v is None else _positive(v), show_default=False)] = None,
    azimuth_bins: Annotated[int | None, typer.Option(
        help="Azimuth bins, a multiple of 16 (default: the demo's 672; the paper's 1024).",
        callback=lambda v: v if v is None else _azimuth_bins(v), show_default=False)] = None,
    max_range: Annotated[float | None, typer.Option(
        help="Points at least this far from the sensor are dropped, m (default: the demo's "
             "100, the paper's).",
        callback=lambda v: v if v is None else _positive(v), show_default=False)] = None,
    fresh_copies: Annotated[float | None, typer.Option(
        help="Chance a training scan is replaced by a new moved copy each epoch (default: "
             "the demo's).", min=0.0, max=1.0, show_default=False)] = None,
    augment_copies: Annotated[int | None, typer.Option(
        help="Moved copies of each training scan, kept with their maps (default: the demo's "
             "3). The step budget stays, so more copies mean fewer epochs.", min=0,
        show_default=False)] = None,
    augment_xy_sigma: Annotated[float | None, typer.Option(
        help="Std of the horizontal sensor move of each moved copy, m (default: the demo's "
             "1; AugmentConfig's is 0.5).", min=0.0, show_default=False)] = None,
    weight_decay: Annotated[float | None, typer.Option(
        help="AdamW's weight decay of the kernels and matrices (default: the demo's 0.15; "
             "0: Adam, as the paper trains).", min=0.0, show_default=False)] = None,
    dropout: Annotated[float | None, typer.Option(
        help="Dropout between the two convolutions of every encoder residual block, in "
             "training only (default: the demo's 0).", min=0.0, max=0.99,
        show_default=False)] = None,
    coordinate_scale: Annotated[float | None, typer.Option(
        help="Metres per network output unit of the scene coordinates (default: the "
             "demo's 20; the paper's 1).",
        callback=lambda v: v if v is None else _positive(v), show_default=False)] = None,
    loss: Annotated[Loss, typer.Option(
        help="Training loss. `mean` trains no reliability, so a --select-ratio below 1 "
             "has nothing to rank its points by.")] = Loss.trr,
    select_ratio: Annotated[float | None, typer.Option(
        help="Fraction of the most reliable points the solver gets (default: the demo's "
             "1.0: every point; the paper's TRR at test keeps 0.5).",
        callback=lambda v: v if v is None else _fraction(v), show_default=False)] = None,
    time_budget: Annotated[float | None, typer.Option(
        help="Wall-clock budget of the whole demo, s: training ends early when the rest "
             "would not fit (default: 900; 0: none).", min=0.0, show_default=False)] = None,
    ground_clearance: Annotated[float | None, typer.Option(
        help="Drop the points at most this many m above the fitted ground (default: the "
             "demo's 0.25; the paper keeps every point).", show_default=False)] = None,
    keep_ground: Annotated[bool, typer.Option(
        help="Keep every point, ground included, as the paper does.")] = False,
) -> None:
    """The CPU demo: synthetic data -> training -> evaluation -> yaw study -> report."""
    from dataclasses import replace

    from leader.demo import DemoConfig, run_demo

    if keep_ground and ground_clearance is not None:
        raise typer.BadParameter("give --keep-ground or --ground-clearance, not both")
    base = DemoConfig()
    grid = base.projection
    projection = replace(grid, voxel_size=voxel_size or grid.voxel_size,
                         azimuth_bins=azimuth_bins or grid.azimuth_bins,
                         max_range=max_range or grid.max_range)
    augment = replace(base.augment,
                      copies=base.augment.copies if augment_copies is None else augment_copies,
                      xy_sigma_m=base.augment.xy_sigma_m if augment_xy_sigma is None
                      else augment_xy_sigma)
    cfg = replace(base, dataset_preset=preset, seed=seed, projection=projection,
                  train=replace(base.train, epochs=epochs or base.train.epochs,
                                seed=base.train.seed if train_seed is None else train_seed,
                                weight_decay=base.train.weight_decay if weight_decay is None
                                else weight_decay,
                                dropout=base.train.dropout if dropout is None else dropout,
                                coordinate_scale=base.train.coordinate_scale
                                if coordinate_scale is None else coordinate_scale,
                                loss=loss.value),
                  train_steps=0 if epochs else base.train_steps,
                  fresh_copies=base.fresh_copies if fresh_copies is None else fresh_copies,
                  augment=augment,
                  select_ratio=base.select_ratio if select_ratio is None else select_ratio,
                  ground_clearance=None if keep_ground else (
                      base.ground_clearance if ground_clearance is None else ground_clearance),
                  time_budget_s=base.time_budget_s if time_budget is None else time_budget)
    summary = run_demo(out, cfg)
    console.print(f"report: {out / 'report.md'} ({summary['seconds']['total']:.0f} s)")
    Console().print((out / "report.md").read_text())


def print_report(metrics: dict) -> None:
    """A rich table of PoseMetrics by sequence."""
    table = Table(title="relocalization errors")
    for col in ("sequence", "frames", "mean m", "median m", "mean deg", "median deg",
                "<0.5 m", "<1 m", "p99 m", "p99 deg", "xy mean m", "xy median m",
                "yaw mean deg", "failures"):
        table.add_column(col, justify="right")
    for name, m in metrics.items():
        table.add_row(name, str(m.frames), f"{m.mean_translation_m:.3f}",
                      f"{m.median_translation_m:.3f}", f"{m.mean_rotation_deg:.2f}",
                      f"{m.median_rotation_deg:.2f}", f"{100 * m.within_m['0.5']:.1f}%",
                      f"{100 * m.within_m['1']:.1f}%", f"{m.p99_translation_m:.2f}",
                      f"{m.p99_rotation_deg:.2f}", f"{m.mean_xy_m:.3f}", f"{m.median_xy_m:.3f}",
                      f"{m.mean_yaw_deg:.2f}", str(m.failures))
    Console().print(table)


def main() -> None:
    """Console entry point: run the app, turning library errors into one clear line."""
    try:
        app()
    except LeaderError as err:
        # One line however long (paths stay whole), and brackets in it are not markup.
        console.print(f"[bold red]error:[/] {escape(str(err))}", soft_wrap=True)
        raise SystemExit(2) from err


if __name__ == "__main__":
    main()
