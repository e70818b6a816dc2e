"""The trained variants of the studies, one run folder each, reused when present.

A variant fixes the grid (the Spatial Transformation on: cylindrical + cyclic encoder; off:
Cartesian + non-cyclic encoder of the same widths) and the training loss; everything else comes
from the :class:`StudySetting`. Preprocessed samples are cached in one folder shared by all
variants (keyed by the preprocessing), so variants on the same grid preprocess once.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

from leader.checkpoint import load_checkpoint
from leader.config import to_dict
from leader.data.learning import prepare_samples, preprocess_config_for
from leader.data.specs import DatasetSpec
from leader.errors import ConfigError
from leader.eval.ablate.setting import StudyData, StudySetting
from leader.io import atomic_write_text
from leader.model import make_config
from leader.preprocess import PreprocessConfig
from leader.train import train
from leader.train.trainer import MODEL_FILE

RUN_CONFIG = "ablation_run.json"


@dataclass(frozen=True)
class Variant:
    name: str
    grid: str  # ProjectionConfig.grid
    loss: str  # leader.loss.LOSSES

    @property
    def spatial_transformation(self) -> bool:
        return self.grid == "cylindrical"


VARIANTS: dict[str, Variant] = {v.name: v for v in (
    Variant("st-trr", "cylindrical", "trr"),
    Variant("st-mean", "cylindrical", "mean"),
    Variant("st-matching", "cylindrical", "matching"),
    Variant("cart-trr", "cartesian", "trr"),
    Variant("cart-mean", "cartesian", "mean"),
)}


def variant_preprocess(spec: DatasetSpec, variant: Variant) -> PreprocessConfig:
    """The dataset's preprocessing on the variant's grid (no phase alignment off the cylinder)."""
    pre = preprocess_config_for(spec)
    if variant.spatial_transformation:
        return pre
    return replace(pre, projection=replace(pre.projection, grid=variant.grid), phase_align=False)


def run_config(data: StudyData, setting: StudySetting, variant: Variant, num_samples: int
               ) -> dict:
    """Everything that decides a variant's run (compared before a run folder is reused)."""
    cfg = replace(setting.train, loss=variant.loss, epochs=setting.epochs(num_samples))
    return {"variant": variant.name, "dataset": data.spec.name, "root": str(data.root),
            "train_frames": [[f.sequence, f.timestamp] for f in data.train_frames],
            "augment": to_dict(setting.augment), "center": [float(c) for c in data.center_3],
            "preprocess": to_dict(variant_preprocess(data.spec, variant)), "train": to_dict(cfg)}


def train_variant(data: StudyData, setting: StudySetting, variant: Variant, runs: Path,
                  progress: bool = True) -> Path:
    """Train ``variant`` into ``runs/<name>`` (resuming), or reuse its finished checkpoint."""
    run = runs / variant.name
    pre = variant_preprocess(data.spec, variant)
    num_samples = len(data.train_frames) * (1 + setting.augment.copies)
    resolved = run_config(data, setting, variant, num_samples)
    _claim(run, resolved)
    if (run / MODEL_FILE).is_file():
        return run / MODEL_FILE
    stride = make_config(setting.train.preset).encoder.total_stride
    samples = prepare_samples(data.train_frames, data.spec, pre, data.center_3, stride,
                              runs / "cache", progress, setting.augment)
    cfg = replace(setting.train, loss=variant.loss, epochs=setting.epochs(len(samples)))
    return train(cfg, samples, pre, data.center_3, run, progress).checkpoint


def _claim(run: Path, resolved: dict) -> None:
    """Write the run's config, or check that the folder holds the same run."""
    path = run / RUN_CONFIG
    if path.is_file():
        held, want = json.loads(path.read_text()), json.loads(json.dumps(resolved))
        if held != want:
            changed = sorted(k for k in want if held.get(k) != want[k])
            raise ConfigError(f"{path}: the folder holds another run (fields {changed} "
                              "differ); remove it or choose another --out")
        return
    run.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(resolved, indent=2))


def check_checkpoint(path: Path, data: StudyData, setting: StudySetting, variant: Variant
                     ) -> None:
    """ConfigError unless the checkpoint at ``path`` was trained as ``variant`` of ``setting``."""
    ckpt = load_checkpoint(path)
    num_samples = len(data.train_frames) * (1 + setting.augment.copies)
    want = json.loads(json.dumps(run_config(data, setting, variant, num_samples)))
    held = {"train": ckpt.extra.get("train"), "preprocess": to_dict(ckpt.preprocess),
            "center": [float(c) for c in ckpt.scene_center]}
    held = json.loads(json.dumps(held))
    changed = sorted(k for k, v in held.items() if v != want[k])
    if changed:
        raise ConfigError(f"{path}: not trained as variant {variant.name} of this setting "
                          f"(fields {changed} differ)")
