"""Frames of a dataset sequence: timestamp, ground-truth pose and scan file, from a spec."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from leader.data.formats.splits import read_split
from leader.data.specs import DatasetSpec
from leader.errors import FormatError


class MissingScanWarning(UserWarning):
    """Ground-truth rows whose scan file is absent were skipped (``leader check`` lists them)."""


@dataclass(frozen=True)
class Frame:
    """One scan with its ground-truth sensor-to-world pose (float64)."""

    sequence: str
    timestamp: int
    pose_44: NDArray[np.float64]
    path: Path


def sequence_frames(spec: DatasetSpec, root: str | Path, sequence: str,
                    require_all: bool = False) -> list[Frame]:
    """Frames of ``sequence`` whose scan file exists (all of them when ``require_all``).

    Skipped rows are announced by a :class:`MissingScanWarning` with their count."""
    ts_n, poses_n44 = spec.read_ground_truth(root, sequence)
    frames = []
    missing = 0
    for t, T in zip(ts_n.tolist(), poses_n44, strict=True):
        path = spec.scan_path(root, sequence, t)
        if path.is_file():
            frames.append(Frame(sequence, int(t), T, path))
        else:
            missing += 1
    if require_all and missing:
        raise FormatError(f"{spec.scan_dir(root, sequence)}: {missing} of {len(ts_n)} scans "
                          f"listed in {spec.ground_truth_path(root, sequence)} are missing")
    if not frames:
        raise FormatError(f"{spec.scan_dir(root, sequence)}: no scan file matches a timestamp "
                          f"of {spec.ground_truth_path(root, sequence)}")
    if missing:
        warnings.warn(f"{spec.scan_dir(root, sequence)}: {missing} of {len(ts_n)} posed frames "
                      "have no scan file and are skipped (`leader check` names them)",
                      MissingScanWarning, stacklevel=2)
    return frames


def split_sequences(spec: DatasetSpec, root: str | Path,
                    which: Literal["train", "test"]) -> tuple[str, ...]:
    """Sequences of a split: those of the split file in the dataset root when it exists (a
    generated dataset may hold fewer sequences than its spec lists), else the spec's."""
    path = spec.split_path(root, which)
    return tuple(read_split(path)) if path.is_file() else spec.split(which)


def split_frames(spec: DatasetSpec, root: str | Path, which: Literal["train", "test"],
                 every: int = 1, limit: int | None = None) -> list[Frame]:
    """Frames of every sequence of a split (see :func:`split_sequences`), keeping every
    ``every``-th, at most ``limit``."""
    frames = [f for seq in split_sequences(spec, root, which)
              for f in sequence_frames(spec, root, seq)[::max(every, 1)]]
    return frames[:limit] if limit else frames
