"""What a check reads once per sequence: the ground truth as stored and the scan files' sizes.

The ground truth is read WITHOUT the validating readers' early exits (they stop at the first
NaN or repeated timestamp): the checks must see and name every bad row. Scans are listed and
stat-ed only; parsing them is left to the checks that need it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import h5py
import numpy as np

from leader.check.findings import Finding, Severity, finding
from leader.data.formats import ground_truth_h5
from leader.data.formats.base import F64, I64, list_timestamped_files
from leader.data.formats.png import PNG_SIGNATURE
from leader.data.specs import DatasetSpec
from leader.errors import FormatError

#: Bytes per point of the fixed-record scan formats (a size that is no multiple: truncated).
SCAN_RECORD_BYTES = {"nclt_sync_bin": 8, "oxford_bin": 16}
#: Formats whose files start with a signature (checked from the first bytes).
SCAN_SIGNATURES = {"oxford_png": PNG_SIGNATURE}

#: Ground-truth formats read raw (every row kept); others go through the validating reader.
RAW_H5_LAYOUTS = {"sgloc_h5": "sgloc", "qeoxford_h5": "qeoxford"}


@dataclass(frozen=True)
class CheckConfig:
    """Settings of ``leader check``; thresholds are where a finding starts."""

    deep: bool = False  # parse every scan and the raw pose / packet files
    ground_truth_only: bool = False  # a copy without scans (e.g. the SGLoc ground-truth release)
    sequences: tuple[str, ...] = ()  # () = the split files' sequences (else the spec's)
    max_test_distance_m: float = 5.0
    sample_scans: int = 20  # scans parsed per sequence without ``deep`` (range statistics)
    ground_scans: int = 5  # scans per sequence whose ground plane is fitted (0: none)
    max_height_offset_m: float = 0.5  # fitted sensor height vs the spec's prior before a warning
    min_points: int = 1000
    max_speed_mps: float = 40.0
    max_turn_rate_dps: float = 180.0
    rotation_tol: float = 1e-5
    max_pose_gap_s: float = 1.0  # largest scan-to-pose time gap before a warning
    progress: bool = True


@dataclass(frozen=True)
class CheckContext:
    """What every check gets besides the sequence: the spec, the dataset root, the settings."""

    spec: DatasetSpec
    root: Path
    config: CheckConfig


@dataclass
class GroundTruth:
    """Poses of a sequence exactly as stored: timestamps may repeat, rows may hold NaN."""

    path: Path
    timestamps_n: I64
    poses_n44: F64

    @property
    def finite_n(self) -> np.ndarray:
        return np.all(np.isfinite(self.poses_n44.reshape(len(self.poses_n44), -1)), axis=1)


@dataclass
class SequenceData:
    """One sequence: its split, its ground truth (None when unreadable) and its scan files."""

    name: str
    split: Literal["train", "test"]
    directory: Path
    scan_dir: Path
    ground_truth: GroundTruth | None = None
    scan_ts_n: I64 = field(default_factory=lambda: np.empty(0, np.int64))
    scan_paths: list[Path] = field(default_factory=list)
    scan_sizes_n: I64 = field(default_factory=lambda: np.empty(0, np.int64))
    empty_n: np.ndarray = field(default_factory=lambda: np.empty(0, bool))  # zero-length files
    truncated_n: np.ndarray = field(default_factory=lambda: np.empty(0, bool))  # partial records

    @property
    def sound_n(self) -> np.ndarray:
        """Scan files whose size and signature are plausible (worth parsing)."""
        return ~self.empty_n & ~self.truncated_n


def read_raw_ground_truth(spec: DatasetSpec, root: Path, sequence: str) -> GroundTruth:
    """The ground-truth file of a sequence, every row kept; FormatError when unreadable."""
    path = spec.ground_truth_path(root, sequence)
    layout = RAW_H5_LAYOUTS.get(spec.ground_truth.format)
    if layout is None:  # no raw reader: the validating one (stops at the first bad row)
        ts, poses = spec.read_ground_truth(root, sequence)
        return GroundTruth(path, ts, poses)
    try:
        with h5py.File(path, "r") as handle:
            rows = np.asarray(handle[ground_truth_h5.POSES_DATASET][()])
            ts = np.asarray(handle[ground_truth_h5.TIMESTAMPS_DATASET][()])
    except (OSError, KeyError) as exc:
        raise FormatError(f"{path}: expected an HDF5 file with datasets "
                          f"'{ground_truth_h5.POSES_DATASET}' and "
                          f"'{ground_truth_h5.TIMESTAMPS_DATASET}', got {exc}") from exc
    if rows.ndim != 2 or rows.shape[1] != 12 or ts.shape != (len(rows),):
        raise FormatError(f"{path}: expected poses (N, 12) and timestamps (N,), got "
                          f"{rows.shape} and {ts.shape}")
    poses = ground_truth_h5.rows_to_poses(rows, layout)
    if spec.ground_truth.apply_extrinsic:
        poses = poses @ spec.extrinsics[spec.ground_truth.apply_extrinsic].pose()
    return GroundTruth(path, ts.astype(np.int64), poses)


def load_sequence(spec: DatasetSpec, root: Path, name: str, split: Literal["train", "test"],
                  config: CheckConfig) -> tuple[SequenceData, list[Finding]]:
    """Read what the checks of one sequence need; missing pieces become findings."""
    seq = SequenceData(name, split, spec.sequence_dir(root, name), spec.scan_dir(root, name))
    if not seq.directory.is_dir():
        return seq, [finding("layout", Severity.ERROR, "sequence directory missing",
                             sequence=name, path=seq.directory)]
    found: list[Finding] = []
    gt_path = spec.ground_truth_path(root, name)
    if not gt_path.is_file():
        found.append(finding("layout", Severity.ERROR, "ground-truth file missing",
                             sequence=name, path=gt_path))
    else:
        try:
            seq.ground_truth = read_raw_ground_truth(spec, root, name)
        except FormatError as exc:
            found.append(finding("ground_truth", Severity.ERROR, str(exc), sequence=name,
                                 path=gt_path))
    if config.ground_truth_only:
        return seq, found
    if not seq.scan_dir.is_dir():
        found.append(finding("layout", Severity.ERROR, "scan directory missing", sequence=name,
                             path=seq.scan_dir))
        return seq, found
    seq.scan_ts_n, seq.scan_paths = list_timestamped_files(seq.scan_dir, spec.layout.scan_suffix)
    seq.scan_sizes_n = np.array([p.stat().st_size for p in seq.scan_paths], dtype=np.int64)
    seq.empty_n, seq.truncated_n = size_masks(spec.layout.scan_format, seq.scan_paths,
                                              seq.scan_sizes_n)
    return seq, found


def size_masks(scan_format: str, paths: list[Path], sizes_n: I64
               ) -> tuple[np.ndarray, np.ndarray]:
    """(zero-length, truncated) masks over scan files, from their sizes and first bytes."""
    empty = sizes_n == 0
    record = SCAN_RECORD_BYTES.get(scan_format)
    truncated = (sizes_n % record != 0) & ~empty if record else np.zeros(len(paths), bool)
    signature = SCAN_SIGNATURES.get(scan_format)
    for i in np.flatnonzero(~empty) if signature else ():
        with open(paths[i], "rb") as handle:
            truncated[i] = handle.read(len(signature)) != signature
    return empty, truncated
