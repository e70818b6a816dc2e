"""What the ablation variants train on and are evaluated on: the quick and the full setting.

Quick (``leader ablate --quick``, 2 CPU cores): the tiny network with the demo recipe (cosine
schedule, lr 3e-3, batch 4) for ~200 steps on a stretch of 16 consecutive training frames
plus 3 moved copies of each, evaluated on the test frames that pass along that stretch (within
2.5 m of one of its interior frames): the setting of tests/test_convergence.py. Full: the
paper's recipe (full network, 50 epochs) on the whole training split, the whole test split.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from leader.data.augment import AugmentConfig
from leader.data.learning import preprocess_config_for, scene_center
from leader.data.sequence import Frame, sequence_frames, split_frames, split_sequences
from leader.data.specs import DatasetSpec
from leader.errors import ConfigError
from leader.train import CPU_RECIPE, TrainConfig

F64 = np.ndarray


@dataclass(frozen=True)
class StudySetting:
    """Training recipe and frame selection shared by every variant of every study."""

    train: TrainConfig = field(default_factory=TrainConfig)
    train_steps: int = 0  # > 0: as many whole epochs as fit in this many steps
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    center_mode: str = "public"
    stretch_frames: int = 0  # > 0: train on this many consecutive frames of one sequence
    train_sequence: str = ""  # the stretch's sequence ("": the first training sequence)
    first: int = -1  # the stretch's first frame (-1: the one most test frames pass along)
    max_offset_m: float = 2.5  # test frames this close to an interior stretch frame
    every_test: int = 1
    limit_test: int = 0
    seed: int = 0  # of the random perturbations

    def __post_init__(self) -> None:
        if self.stretch_frames and self.stretch_frames < 3:
            raise ConfigError(f"stretch_frames: expected 0 or >= 3, got {self.stretch_frames}")

    def epochs(self, num_samples: int) -> int:
        if not self.train_steps:
            return self.train.epochs
        per_epoch = -(-num_samples // self.train.batch_size)
        return max(1, self.train_steps // per_epoch)


# The paper trains without yaw turns; so do the quick setting's moved copies (they keep the
# recorded heading). With phase alignment a turn changes nothing the Spatial Transformation
# model sees beyond a whole-bin shift, but a Cartesian model trained on turned copies learns
# some yaw robustness, which would blur what Table 3 measures.
# 192 steps (12 epochs of 16 batches; tests/test_convergence.py trains as many): against 288,
# the suite's two slow tests save ~100 s; the ST + TRR error over seeds 20-23 rises from
# 0.63-0.72 m to 0.63-1.00 m and every trend holds as before (BENCHMARKS.md). The demo's
# coarser grid at 288 steps took as long and erred more (0.84-1.06 m).
QUICK = StudySetting(
    train=CPU_RECIPE,
    train_steps=192, augment=AugmentConfig(copies=3, full_yaw=False), center_mode="mean",
    stretch_frames=16)
FULL = StudySetting()


@dataclass(frozen=True)
class StudyData:
    """The frames of a setting on one dataset root, and the scene centre of its training."""

    spec: DatasetSpec
    root: Path
    train_frames: list[Frame]
    test_frames: list[Frame]
    center_3: F64


def _xy(frames: list[Frame]) -> F64:
    return np.array([f.pose_44[:2, 3] for f in frames])


def along_stretch(train_frames: list[Frame], frames: list[Frame], max_offset_m: float
                  ) -> list[Frame]:
    """The ``frames`` within ``max_offset_m`` of a training frame that is not an end."""
    train_n2 = _xy(train_frames)
    kept = []
    for f in frames:
        d = np.linalg.norm(train_n2 - f.pose_44[:2, 3], axis=1)
        if 0 < d.argmin() < len(train_frames) - 1 and d.min() < max_offset_m:
            kept.append(f)
    return kept


def best_stretch_start(run: list[Frame], test: list[Frame], length: int, max_offset_m: float
                       ) -> int:
    """First frame of the ``length``-frame window of ``run`` most test frames pass along."""
    if len(run) < length:
        raise ConfigError(f"stretch_frames: the run has only {len(run)} frames, need {length}")
    counts = [len(along_stretch(run[i:i + length], test, max_offset_m))
              for i in range(len(run) - length + 1)]
    return int(np.argmax(counts))  # the earliest of the best windows


def _test_frames(spec: DatasetSpec, root: Path, setting: StudySetting) -> list[Frame]:
    return split_frames(spec, root, "test", setting.every_test)


def select_data(spec: DatasetSpec, root: str | Path, setting: StudySetting) -> StudyData:
    """Training and evaluation frames of ``setting`` (see the module docstring)."""
    root = Path(root)
    test = _test_frames(spec, root, setting)
    if setting.stretch_frames:
        sequence = setting.train_sequence or split_sequences(spec, root, "train")[0]
        run = sequence_frames(spec, root, sequence)
        first = (setting.first if setting.first >= 0 else
                 best_stretch_start(run, test, setting.stretch_frames, setting.max_offset_m))
        train = run[first:first + setting.stretch_frames]
        test = along_stretch(train, test, setting.max_offset_m)
        if not test:
            raise ConfigError(f"{root}: no test frame passes within {setting.max_offset_m} m "
                              f"of training frames {first}..{first + len(train) - 1} of "
                              f"{sequence}")
    else:
        train = split_frames(spec, root, "train")
    if setting.limit_test:
        test = test[:setting.limit_test]
    poses = np.stack([f.pose_44 for f in train])
    max_range = preprocess_config_for(spec).projection.max_range  # the same on both grids
    center = scene_center(poses, max_range, setting.center_mode)
    return StudyData(spec, root, train, test, center)


def with_overrides(setting: StudySetting, **train_overrides) -> StudySetting:
    """The setting with fields of its TrainConfig replaced (e.g. ``device``)."""
    return replace(setting, train=replace(setting.train, **train_overrides))
