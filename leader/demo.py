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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from leader.config import to_dict
from leader.data.specs import load_spec
from leader.eval.metrics import PoseMetrics
from leader.io import atomic_write_text
from leader.train import TrainConfig

YAW_ANGLES_DEG = (5.625, 90.0, 180.0, 1.0, 2.8125, 33.3)


@dataclass(frozen=True)
class DemoConfig:
    dataset_preset: str = "nclt-tiny"
    seed: int = 0
    # Measured on nclt-tiny (BENCHMARKS.md): lr 1e-3 with a slow decay beats 3e-3 and 1e-2;
    # TRR beats the mean Euclidean loss; the loss still falls after 30 epochs.
    train: TrainConfig = field(default_factory=lambda: TrainConfig(
        preset="tiny", epochs=30, batch_size=4, lr=1e-3, lr_gamma=0.97, seed=20,
        coordinate_scale=20.0))
    center_mode: str = "mean"
    every_test: int = 1


def _generate(cfg: DemoConfig, root: Path) -> dict[str, int]:
    from synth.generate import generate, make_config

    report = generate(make_config(cfg.dataset_preset, cfg.seed), root, preview=True)
    return report.sequences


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
    from leader.relocalizer import Relocalizer
    from leader.train.workflow import DataConfig, train_on_dataset

    out = Path(out_dir)
    t0 = time.perf_counter()
    root = out / "data"
    sequences = _generate(cfg, root)
    spec = load_spec("synthetic-nclt")
    t1 = time.perf_counter()
    result = train_on_dataset(spec, root, out / "train", cfg.train,
                              DataConfig(center_mode=cfg.center_mode), progress=progress)
    t2 = time.perf_counter()
    normal = evaluate_checkpoint(result.checkpoint, spec, root, out / "eval",
                                 EvalConfig(every=cfg.every_test), progress)
    turned = evaluate_checkpoint(result.checkpoint, spec, root, out / "eval_random_yaw",
                                 EvalConfig(every=cfg.every_test, yaw="random"), progress)
    t3 = time.perf_counter()
    frame = split_frames(spec, root, "test")[0]
    scan = spec.read_scan(frame.path)
    xyzi = np.column_stack([scan.points, scan.intensity]).astype(np.float64)
    yaw_rows = yaw_study(Relocalizer.from_checkpoint(result.checkpoint), xyzi, YAW_ANGLES_DEG,
                         frame.pose_44)
    summary = {
        "config": to_dict(cfg), "sequences": sequences,
        "train": {"steps": result.steps, "first_loss": result.losses[0],
                  "last_loss": result.losses[-1]},
        "eval": normal.as_dict(), "eval_random_yaw": turned.as_dict(),
        "yaw_study": [r.as_dict() for r in yaw_rows],
        "seconds": {"generate": t1 - t0, "train": t2 - t1, "evaluate": t3 - t2,
                    "total": time.perf_counter() - t0},
    }
    atomic_write_text(out / "report.json", json.dumps(summary, indent=2))
    atomic_write_text(out / "report.md", _report_md(summary, normal, turned, yaw_rows, out))
    return summary


def _report_md(s: dict, normal, turned, yaw_rows, out: Path) -> str:
    secs = s["seconds"]
    lines = [
        "# LEADER CPU demo", "",
        f"Synthetic dataset `{s['config']['dataset_preset']}` (seed {s['config']['seed']}): "
        + ", ".join(f"{k}: {v} frames" for k, v in s["sequences"].items()) + ".",
        f"Training: {s['train']['steps']} steps of the `{s['config']['train']['preset']}` "
        f"network, loss {s['train']['first_loss']:.2f} -> {s['train']['last_loss']:.2f}.",
        f"Time: generate {secs['generate']:.0f} s, train {secs['train']:.0f} s, evaluate "
        f"{secs['evaluate']:.0f} s.", "",
        "## Relocalization on the test runs", "",
        *_metrics_rows(normal.per_sequence | {"all": normal.overall}), "",
        "## The same scans, each turned by a random yaw", "",
        *_metrics_rows(turned.per_sequence | {"all": turned.overall}), "",
        "## Yaw study on one test scan", "",
        "Turns by multiples of 5.625 deg (16 azimuth bins, the encoder stride) are exact "
        "symmetries; other angles re-grid the voxels and are measured here.", "",
        "| yaw deg | pose change m | pose change deg | residual median m | p90 m | "
        "un-turned median m |", "| ---: | ---: | ---: | ---: | ---: | ---: |",
        *[f"| {r.angle_deg:g} | {r.pose_translation_change_m:.2e} | "
          f"{r.pose_rotation_change_deg:.2e} | {r.residual_median_m:.3f} | "
          f"{r.residual_p90_m:.3f} | {r.base_residual_median_m:.3f} |" for r in yaw_rows], "",
        "Figures: " + ", ".join(f"`{p.relative_to(out)}`" for p in
                                sorted(out.glob("**/*.png"))), "",
    ]
    return "\n".join(lines)
