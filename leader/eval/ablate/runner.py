"""Run studies end to end: train the variants they need, evaluate, write the tables.

Writes into ``out``: ``runs/<variant>/`` (training, resumable), ``evals/<variant>/<condition>/``
(errors.csv, summary.json, figures), ``tables/<study>.md`` and ``ablation.md`` / ``ablation.json``
with every number. Everything already finished is reused, so an interrupted run resumes.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from leader.config import to_dict
from leader.data.specs import DatasetSpec
from leader.errors import ConfigError
from leader.eval.ablate.context import AblationContext
from leader.eval.ablate.setting import StudySetting, select_data
from leader.eval.ablate.studies import STUDIES
from leader.eval.ablate.tables import Table
from leader.io import atomic_write_text


@dataclass
class AblationResult:
    tables: list[Table]
    seconds: dict[str, float]  # per study (training included), and "total"
    out: Path


def check_studies(names: Sequence[str]) -> list[str]:
    unknown = [n for n in names if n not in STUDIES]
    if unknown:
        raise ConfigError(f"study: expected some of {list(STUDIES)}, got {unknown}")
    return list(names) or list(STUDIES)


def run_ablation(spec: DatasetSpec, root: str | Path, out: str | Path,
                 setting: StudySetting, studies: Sequence[str] = (), progress: bool = True
                 ) -> AblationResult:
    """Run ``studies`` (all when empty) on ``root``; see the module docstring."""
    names = check_studies(studies)
    out = Path(out)
    data = select_data(spec, root, setting)
    ctx = AblationContext(data, setting, out, progress)
    tables, seconds = [], {}
    t_all = time.perf_counter()
    for name in names:
        t0 = time.perf_counter()
        for variant in STUDIES[name].variants:
            ctx.checkpoint(variant)
        table = STUDIES[name].build(ctx)
        seconds[name] = time.perf_counter() - t0
        atomic_write_text(out / "tables" / f"{name}.md", table.markdown())
        tables.append(table)
    seconds["total"] = time.perf_counter() - t_all
    result = AblationResult(tables, seconds, out)
    _write_summary(result, data, setting, spec)
    return result


def _write_summary(result: AblationResult, data, setting: StudySetting, spec: DatasetSpec
                   ) -> None:
    frames = (f"{len(data.train_frames)} training frames "
              f"(x{1 + setting.augment.copies} with moved copies), "
              f"{len(data.test_frames)} test frames")
    head = [f"# Ablation studies on {spec.name} ({data.root})", "",
            f"Setting: {frames}; preset {setting.train.preset}. Time per study (s, training "
            "included): " + ", ".join(f"{k} {v:.0f}" for k, v in result.seconds.items()), "",
            "Figures of each evaluation: `evals/<variant>/<condition>/*.png`.", ""]
    body = [t.markdown() for t in result.tables]
    atomic_write_text(result.out / "ablation.md", "\n".join(head + body))
    summary = {"dataset": spec.name, "root": str(data.root), "setting": to_dict(setting),
               "train_frames": len(data.train_frames), "test_frames": len(data.test_frames),
               "seconds": result.seconds, "tables": [t.as_dict() for t in result.tables]}
    atomic_write_text(result.out / "ablation.json", json.dumps(summary, indent=2))
