"""The ``leader`` command line: a typer app with one subcommand per task.

Each command builds config dataclasses from its options, calls the library, and prints a rich
table; heavy imports happen inside the commands so that ``leader --help`` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from leader.errors import LeaderError
from synth.cli import synth_command, synth_presets_command

app = typer.Typer(
    name="leader",
    help="LEADER LiDAR relocalization: synthetic data, training, evaluation.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="rich",
)
console = Console(stderr=True)
app.command("synth")(synth_command)
app.command("synth-presets")(synth_presets_command)

DatasetOpt = Annotated[str, typer.Option(help="Dataset spec name (datasets/*.toml) or path.")]
RootOpt = Annotated[Path, typer.Option(help="Dataset root folder.", exists=True,
                                       file_okay=False)]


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


@app.command("train")
def train_command(
    dataset: DatasetOpt,
    root: RootOpt,
    out: Annotated[Path, typer.Option(help="Run folder (resumes when it holds a state).")],
    preset: Annotated[str, typer.Option(help="Model preset: full | tiny.")] = "full",
    loss: Annotated[str, typer.Option(help="trr | mean | matching.")] = "trr",
    epochs: int = 50,
    batch_size: int = 25,
    lr: float = 1e-3,
    lr_gamma: Annotated[float, typer.Option(help="Per-epoch decay (schedule step).")] = 0.9,
    schedule: Annotated[str, typer.Option(help="step (paper) | cosine (warm-up + cosine).")
                        ] = "step",
    warmup_steps: Annotated[int, typer.Option(help="Warm-up steps (schedule cosine).")] = 0,
    seed: int = 20,
    max_steps: Annotated[int, typer.Option(help="Stop after this many steps (0: no cap).")] = 0,
    every: Annotated[int, typer.Option(help="Use every n-th training frame.")] = 1,
    coordinate_scale: Annotated[float, typer.Option(help="Metres per network unit.")] = 1.0,
    center: Annotated[str, typer.Option(help="Scene centre: public | mean.")] = "public",
    rectifier: Annotated[str, typer.Option(help="patchwork | none.")] = "patchwork",
    augment_copies: Annotated[int, typer.Option(
        help="Copies of each scan from a sensor turned by a random yaw and moved ~0.5 m.")] = 0,
    device: str = "cpu",
) -> None:
    """Train LEADER on the training split of a dataset (paper defaults)."""
    from dataclasses import replace

    from leader.data.augment import AugmentConfig
    from leader.data.learning import preprocess_config_for
    from leader.data.specs import load_spec
    from leader.train import TrainConfig
    from leader.train.workflow import DataConfig, train_on_dataset

    spec = load_spec(dataset)
    config = TrainConfig(preset=preset, loss=loss, epochs=epochs, batch_size=batch_size, lr=lr,
                         lr_gamma=lr_gamma, schedule=schedule, warmup_steps=warmup_steps,
                         seed=seed, coordinate_scale=coordinate_scale, device=device,
                         max_steps=max_steps)
    pre = replace(preprocess_config_for(spec), rectifier=rectifier)
    data = DataConfig(every=every, center_mode=center,
                      augment=AugmentConfig(copies=augment_copies))
    result = train_on_dataset(spec, root, out, config, data, pre)
    console.print(f"trained {result.steps} steps, last loss {result.losses[-1]:.3f}; "
                  f"checkpoint: {result.checkpoint}")


@app.command("eval")
def eval_command(
    checkpoint: Annotated[Path, typer.Option(help="model.pt written by `leader train`.",
                                             exists=True, dir_okay=False)],
    dataset: DatasetOpt,
    root: RootOpt,
    out: Annotated[Path | None, typer.Option(help="Write errors.csv, summary, plots.")] = None,
    split: str = "test",
    every: int = 1,
    limit: int = 0,
    solver: Annotated[str, typer.Option(help="sc2pcr | ransac.")] = "sc2pcr",
    yaw: Annotated[str, typer.Option(help="Turn scans: none | random | <degrees>.")] = "none",
    seed: int = 0,
    phase_passes: Annotated[int, typer.Option(
        help="Encode each scan at K sub-grid phase offsets and solve once on the pooled "
             "correspondences (K x the network time).")] = 1,
    select_ratio: Annotated[float, typer.Option(
        help="Fraction of the most reliable points the solver gets (eq. selection); 1.0 "
             "turns TRR at test off.")] = 0.5,
) -> None:
    """Relocalize every frame of a split and report the pose errors."""
    from leader.data.specs import load_spec
    from leader.eval.workflow import EvalConfig, evaluate_checkpoint

    config = EvalConfig(split, every, limit, solver, yaw, seed, phase_passes,
                        select_ratio=select_ratio)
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
        help="2-CPU setting: tiny network, 300 steps on a 16-frame stretch (+3 moved "
             "copies), the test frames along it.")] = False,
    train_sequence: Annotated[str, typer.Option(
        help="--quick: the sequence of the training stretch (default: the first).")] = "",
    first: Annotated[int, typer.Option(
        help="--quick: first frame of the stretch (default: the one most test frames pass "
             "along).")] = -1,
    device: str = "cpu",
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
    preset: Annotated[str, typer.Option(help="Synthetic dataset preset.")] = "nclt-tiny",
    seed: int = 0,
    epochs: Annotated[int, typer.Option(help="Training epochs of the tiny network.")] = 50,
) -> None:
    """The CPU demo: synthetic data -> training -> evaluation -> yaw study -> report."""
    from dataclasses import replace

    from leader.demo import DemoConfig, run_demo

    base = DemoConfig()
    cfg = replace(base, dataset_preset=preset, seed=seed,
                  train=replace(base.train, epochs=epochs))
    summary = run_demo(out, cfg)
    console.print(f"report: {out / 'report.md'} ({summary['seconds']['total']:.0f} s)")
    Console().print((out / "report.md").read_text())


def print_report(metrics: dict) -> None:
    """A rich table of PoseMetrics by sequence."""
    table = Table(title="relocalization errors")
    for col in ("sequence", "frames", "mean m", "median m", "mean deg", "median deg",
                "<0.5 m", "<1 m", "failures"):
        table.add_column(col, justify="right")
    for name, m in metrics.items():
        table.add_row(name, str(m.frames), f"{m.mean_translation_m:.3f}",
                      f"{m.median_translation_m:.3f}", f"{m.mean_rotation_deg:.2f}",
                      f"{m.median_rotation_deg:.2f}", f"{100 * m.within_m['0.5']:.1f}%",
                      f"{100 * m.within_m['1']:.1f}%", str(m.failures))
    Console().print(table)


def main() -> None:
    """Console entry point: run the app, turning library errors into one clear line."""
    try:
        app()
    except LeaderError as err:
        console.print(f"[bold red]error:[/] {err}")
        raise SystemExit(2) from err


if __name__ == "__main__":
    main()
