"""Typer command functions of the dataset generator (``leader synth``, wired in leader/cli.py).

Heavy imports (the city, MuJoCo, Open3D) happen inside the functions, so ``--help`` is fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

#: The ray casters of synth.sensor.raycast.BACKENDS (literal: --help must not import Open3D).
BACKEND_NAMES = ("open3d", "trimesh", "mujoco")


def _backend(name: str) -> str:
    """Callback: refuse an unknown ray caster before the (long) planning starts."""
    if name not in BACKEND_NAMES:
        raise typer.BadParameter(f"{name!r} is not one of "
                                 f"{', '.join(repr(b) for b in BACKEND_NAMES)}")
    return name


PresetOpt = Annotated[str | None, typer.Option(
    help="Dataset preset: [bold]nclt-tiny[/], nclt-small, nclt-paper, oxford-tiny, "
         "oxford-small, oxford-paper (see [cyan]leader synth-presets[/]). Required unless "
         "--from-pcap.", show_default=False)]
OutOpt = Annotated[Path, typer.Option(
    help="Dataset root to write (created; an interrupted generation resumes here).",
    show_default=False)]


def synth_command(
    out: OutOpt,
    preset: PresetOpt = None,
    seed: Annotated[int, typer.Option(
        help="Seed of the city, the runs and every frame's noise.")] = 0,
    format: Annotated[str | None, typer.Option(
        "--format", help="Comma-separated formats: the preset's layout ([bold]nclt[/] or "
        "[bold]oxford[/]), [bold]native[/] (per-point simulator truth) and/or [bold]pcap[/] "
        "(HDL-32E UDP data packets, one pcap per sequence and sensor). Default: the "
        "layout.")] = None,
    shard: Annotated[str | None, typer.Option(
        help="Generate only shard [bold]i/n[/] of the frames (k % n == i of every sequence), "
        "e.g. for a cluster job array; shards merge into the full dataset byte for "
        "byte.")] = None,
    workers: Annotated[int, typer.Option(
        min=1, help="Local worker processes (each a sub-shard).")] = 1,
    preview: Annotated[bool, typer.Option(
        help="Write preview PNGs (city top view with the trajectories, a sample scan) into "
        "[cyan]<out>/preview[/].")] = False,
    trajectory: Annotated[Path | None, typer.Option(
        exists=True, dir_okay=False, help="Drive every sequence along a REAL trajectory from a "
        "ground-truth h5 file (SGLoc layout), placed into the city.")] = None,
    trajectory_start: Annotated[float, typer.Option(
        help="Start of the --trajectory window, seconds after its first row.")] = 0.0,
    trajectory_duration: Annotated[float | None, typer.Option(
        help="Length of the --trajectory window in seconds (default: to the end).")] = None,
    trajectory_frame: Annotated[str, typer.Option(
        help="Poses of --trajectory: [bold]body[/] (NCLT) or [bold]velodyne_left[/] "
        "(Oxford).")] = "body",
    trajectory_mode: Annotated[str, typer.Option(
        help="[bold]kinematic[/] (draped on the terrain) or [bold]physics[/] (the platform "
        "follows the track).")] = "kinematic",
    frames: Annotated[int | None, typer.Option(
        min=0, help="Cap on the frames per sequence (the drive stops after them).")] = None,
    distortion: Annotated[bool, typer.Option(
        help="Motion distortion: each column at its own pose ([bold]--no-distortion[/]: the "
        "whole revolution at the frame's pose).")] = True,
    backend: Annotated[str, typer.Option(
        help="Ray caster: open3d, trimesh or mujoco.", callback=_backend)] = "open3d",
    plan_only: Annotated[bool, typer.Option(
        help="Plan, drive and write the sequence files only (then run the shards).")] = False,
    progress: Annotated[bool, typer.Option(help="Progress bars.")] = True,
    from_pcap: Annotated[Path | None, typer.Option(
        "--from-pcap", exists=True, dir_okay=False, help="Instead of generating: rebuild "
        "[cyan]<out>/velodyne_sync/<utime>.bin[/] scans from the revolutions of an HDL-32E "
        "pcap (e.g. one written by [bold]--format pcap[/]).")] = None,
    cut_azimuth: Annotated[float | None, typer.Option(
        help="With --from-pcap: packet azimuth (deg) where a revolution starts (default: "
        "the first block's).")] = None,
) -> None:
    """Generate a synthetic LiDAR dataset (NCLT or Oxford layout) with exact ground truth."""
    from rich.console import Console

    if from_pcap is not None:
        from synth.output.packets import rebuild_sync_scans

        paths = rebuild_sync_scans(from_pcap, out, cut_azimuth, progress)
        Console(stderr=True).print(f"[bold green]{from_pcap.name}[/] -> {out}/velodyne_sync: "
                                   f"{len(paths)} scans")
        return
    if preset is None:
        raise typer.BadParameter("give --preset (or --from-pcap)", param_hint="--preset")
    from synth.output.generate import generate, make_config, parse_shard
    from synth.output.sequences import TrajectorySource

    source = None
    if trajectory is not None:
        source = TrajectorySource(str(trajectory), trajectory_start, trajectory_duration,
                                  trajectory_frame, trajectory_mode)
    formats = tuple(f.strip() for f in format.split(",") if f.strip()) if format else None
    cfg = make_config(preset, seed, formats=formats, max_frames=frames,
                      distortion=None if distortion else False,
                      backend=None if backend == "open3d" else backend, trajectory=source)
    report = generate(cfg, out, shard=parse_shard(shard), workers=workers, preview=preview,
                      plan_only=plan_only, progress=progress)
    console = Console(stderr=True)
    total = sum(report.sequences.values())
    console.print(f"[bold green]{cfg.preset.name}[/] -> {report.root}: "
                  f"{len(report.sequences)} sequences, {total} frames, "
                  f"{report.frames_written} written now")


def synth_presets_command() -> None:
    """List the dataset presets of ``leader synth``."""
    from rich.console import Console
    from rich.table import Table

    from synth.output.presets import PRESETS

    table = Table("preset", "layout", "city", "platform", "train", "test", "frame Hz",
                  "description")
    for p in PRESETS.values():
        city = p.city + ("" if p.district_m is None else
                         f" ({p.district_m[0]:g}x{p.district_m[1]:g} m)")
        table.add_row(p.name, p.layout, city, p.platform, str(len(p.train)), str(len(p.test)),
                      f"{p.frame_rate_hz:g}", p.description)
    Console().print(table)
