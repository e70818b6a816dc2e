"""What the studies share: the data, the variants' checkpoints (trained on first use) and the
evaluations (each run once per variant, perturbation and selection ratio, kept on disk)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from leader.eval.ablate.setting import StudyData, StudySetting
from leader.eval.ablate.variants import VARIANTS, check_checkpoint, train_variant
from leader.eval.evaluate import evaluate
from leader.eval.metrics import PoseMetrics
from leader.eval.perturb import FramePerturbation, Perturbation, get_perturbation
from leader.eval.quartiles import GroupResult, reliability_group_study
from leader.io import atomic_write_text
from leader.relocalizer import InferenceConfig, Relocalizer


@dataclass(frozen=True)
class EvalRecord:
    """One evaluation of one variant: pose metrics, mean inference time, model size, and the
    ground rectifier its scans went through at test."""

    metrics: PoseMetrics
    time_ms: float
    parameters: int
    checkpoint_mtime_ns: int
    rectifier: str

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EvalRecord:
        return cls(PoseMetrics(**d["metrics"]), float(d["time_ms"]), int(d["parameters"]),
                   int(d["checkpoint_mtime_ns"]), str(d.get("rectifier", "")))


RECORD_FILE = "ablation_record.json"


class AblationContext:
    """Checkpoints and evaluations of the variants, computed on first use and reused."""

    def __init__(self, data: StudyData, setting: StudySetting, out: Path,
                 progress: bool = True) -> None:
        self.data, self.setting, self.out, self.progress = data, setting, Path(out), progress
        self._checkpoints: dict[str, Path] = {}

    def checkpoint(self, variant: str) -> Path:
        if variant not in self._checkpoints:
            self._checkpoints[variant] = train_variant(self.data, self.setting,
                                                       VARIANTS[variant], self.out / "runs",
                                                       self.progress)
        return self._checkpoints[variant]

    def use_checkpoint(self, variant: str, path: Path) -> None:
        """Adopt a checkpoint trained elsewhere as ``variant``, after checking that it was
        trained the way this setting trains the variant (loss, recipe, preprocessing)."""
        check_checkpoint(path, self.data, self.setting, VARIANTS[variant])
        self._checkpoints[variant] = Path(path)

    def relocalizer(self, variant: str, select_ratio: float = 0.5, level: bool = True
                    ) -> Relocalizer:
        """The variant's checkpoint; without ``level`` its scans are not levelled at test
        (rectifier "height": the ground's height is still corrected, its tilt not)."""
        inference = InferenceConfig(select_ratio=select_ratio)
        overrides = {} if level else {"rectifier": "height"}
        return Relocalizer.from_checkpoint(self.checkpoint(variant), inference=inference,
                                           **overrides)

    def evaluate(self, variant: str, perturbation: str | Perturbation = "none",
                 select_ratio: float = 0.5, level: bool = True) -> EvalRecord:
        """Pose errors of ``variant`` on the test frames under ``perturbation`` (scans not
        levelled at test without ``level``)."""
        pert = get_perturbation(perturbation) if isinstance(perturbation, str) else perturbation
        name = f"{pert.name}_select{select_ratio:g}" + ("" if level else "_unlevelled")
        folder = self.out / "evals" / variant / name
        ckpt = self.checkpoint(variant)
        mtime = ckpt.stat().st_mtime_ns
        cached = _read_record(folder / RECORD_FILE, mtime)
        if cached is not None:
            return cached
        reloc = self.relocalizer(variant, select_ratio, level)
        moved = FramePerturbation(pert, self.setting.seed)
        frames = [moved.frame(f) for f in self.data.test_frames]
        report = evaluate(reloc, self.data.spec, frames, folder, moved, self.progress)
        times = [r.time_ms for r in report.frames if np.isfinite(r.time_ms)]
        record = EvalRecord(report.overall, float(np.mean(times)) if times else float("nan"),
                            reloc.model.num_parameters(), mtime, reloc.preprocess.rectifier)
        atomic_write_text(folder / RECORD_FILE, json.dumps(record.as_dict(), indent=2))
        return record

    def reliability_groups(self, variant: str, parts: int = 4) -> list[GroupResult]:
        """Table S3: the pose from each reliability group alone (not cached: one pass)."""
        reloc = self.relocalizer(variant)
        return reliability_group_study(reloc, self.data.spec, self.data.test_frames, parts,
                                       self.progress)


def _read_record(path: Path, mtime: int) -> EvalRecord | None:
    """A finished evaluation of the same checkpoint, or None."""
    if not path.is_file():
        return None
    record = EvalRecord.from_dict(json.loads(path.read_text()))
    # A record from before the rectifier was recorded is evaluated again.
    return record if record.checkpoint_mtime_ns == mtime and record.rectifier else None
