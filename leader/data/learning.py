"""Training samples: preprocessed scans with scene-coordinate targets, cached on disk.

The targets belong to the encoder-output voxels (stride 16), whose coordinates depend only on
the input voxels, so they are computed once here instead of in every training step.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from leader.config import to_dict
from leader.data.augment import NO_AUGMENT, AugmentConfig, draw_motion, move_sensor
from leader.data.sequence import Frame
from leader.data.specs import DatasetSpec
from leader.geometry import grids
from leader.io import atomic_path
from leader.preprocess import PreprocessConfig, preprocess_scan, scene_coordinate_targets

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class TrainingSample:
    """Network input of one scan and the targets of its encoder-output voxels."""

    coords_m3: NDArray[np.int64]
    features_m3: NDArray[np.float32]
    out_coords_k3: NDArray[np.int64]
    targets_k3: NDArray[np.float32]  # world coordinates minus the scene centre
    name: str = ""  # "<sequence>_<timestamp>[_<augmentation>]", for messages


def scene_center(poses_n44: F64, max_range: float, mode: str = "public") -> F64:
    """The float64 offset subtracted from all targets.

    "public": (mean x, mean y, min z) of the training poses shifted by (0, 0, -2 max_range), as
    the authors' code; "mean": the mean training position.
    """
    t_n3 = np.asarray(poses_n44, dtype=np.float64)[:, :3, 3]
    if mode == "mean":
        return t_n3.mean(axis=0)
    if mode != "public":
        raise ValueError(f"center mode: expected 'public' or 'mean', got {mode!r}")
    return np.array([t_n3[:, 0].mean(), t_n3[:, 1].mean(), t_n3[:, 2].min() - 2 * max_range])


def output_coords(coords_m3: NDArray[np.int64], stride: int) -> NDArray[np.int64]:
    """Voxel coordinates at ``stride``, sorted as the sparse engine orders them (rows in
    lexicographic order, as ``np.unique(..., axis=0)``, via one integer key per row: ~6x
    faster, which matters for moved copies drawn every epoch)."""
    c_m3 = np.floor_divide(coords_m3, stride) * stride
    if len(c_m3) == 0:
        return c_m3.reshape(0, 3)
    low_3, span_3 = c_m3.min(axis=0), np.ptp(c_m3, axis=0) + 1
    key_m = ((c_m3[:, 0] - low_3[0]) * span_3[1] + c_m3[:, 1] - low_3[1]) * span_3[2] \
        + c_m3[:, 2] - low_3[2]
    return c_m3[np.unique(key_m, return_index=True)[1]]


def prepare_sample(points_xyzi_n4: NDArray, pose_44: F64, preprocess: PreprocessConfig,
                   center_3: F64, stride: int) -> TrainingSample:
    """Preprocess one scan and compute the targets of its stride-``stride`` voxels."""
    scan = preprocess_scan(points_xyzi_n4, preprocess)
    out_k3 = output_coords(scan.coords_m3, stride)
    local_k3 = grids.voxel_points(out_k3, stride, preprocess.projection)
    targets = scene_coordinate_targets(local_k3, pose_44, scan.T_plane_44, center_3)
    return TrainingSample(scan.coords_m3, scan.features_m3, out_k3, targets.astype(np.float32))


def cache_dir(cache_root: Path, preprocess: PreprocessConfig, center_3: F64, stride: int
               ) -> Path:
    key = json.dumps({"pre": to_dict(preprocess), "center": [float(c) for c in center_3],
                      "stride": stride}, sort_keys=True)
    return cache_root / hashlib.sha256(key.encode()).hexdigest()[:16]


def load_sample(path: Path) -> TrainingSample:
    """A sample written by :func:`save_sample`; its name is the file's."""
    with np.load(path) as z:
        return TrainingSample(z["coords"], z["features"], z["out_coords"], z["targets"],
                              path.stem)


def save_sample(path: Path, s: TrainingSample, compress: bool = False) -> None:
    """Write ``s`` atomically (zip-compressed when ``compress``)."""
    save = np.savez_compressed if compress else np.savez
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        save(handle, coords=s.coords_m3, features=s.features_m3, out_coords=s.out_coords_k3,
             targets=s.targets_k3)


def prepare_samples(frames: Sequence[Frame], spec: DatasetSpec, preprocess: PreprocessConfig,
                    center_3: F64, stride: int, cache_root: Path | None = None,
                    progress: bool = True, augment: AugmentConfig = NO_AUGMENT
                    ) -> list[TrainingSample]:
    """Training samples of ``frames`` and of ``augment.copies`` moved copies of each.

    With a cache folder, finished scans are reused (resume; :func:`leader.data.cache.build_cache`).
    """
    if cache_root is not None:
        from leader.data.cache import build_cache  # it builds on this module

        cache = build_cache(frames, spec, preprocess, center_3, stride, Path(cache_root),
                            augment, progress=progress)
        return [cache.load(i) for i in range(len(cache))]
    samples = []
    for f in tqdm(frames, desc="preprocess", unit="scan", disable=not progress):
        scan = spec.read_scan(f.path)
        samples += [prepare_copy(scan, f, copy, augment, preprocess, center_3, stride)
                    for copy in range(1 + augment.copies)]
    return samples


def sample_name(frame: Frame, augment: AugmentConfig, copy: int) -> str:
    """Name (and cache file stem) of copy ``copy`` of a frame; copy 0 is the recorded scan."""
    name = f"{frame.sequence}_{frame.timestamp}"
    return f"{name}_{_augment_key(augment, copy)}" if copy else name


def prepare_copy(scan, frame: Frame, copy: int, augment: AugmentConfig,
                 preprocess: PreprocessConfig, center_3: F64, stride: int) -> TrainingSample:
    """The sample of copy ``copy`` of ``frame`` from its read ``scan`` (a ``Scan``)."""
    xyzi = np.column_stack([scan.points, scan.intensity])
    pose = frame.pose_44
    if copy:
        xyzi, pose = move_sensor(xyzi, pose, draw_motion(augment, copy, frame.timestamp))
    s = prepare_sample(xyzi, pose, preprocess, center_3, stride)
    return TrainingSample(s.coords_m3, s.features_m3, s.out_coords_k3, s.targets_k3,
                          sample_name(frame, augment, copy))


def _augment_key(augment: AugmentConfig, copy: int) -> str:
    key = json.dumps(to_dict(augment) | {"copies": 0}, sort_keys=True)
    return f"aug{hashlib.sha256(key.encode()).hexdigest()[:8]}_{copy}"


def preprocess_config_for(spec: DatasetSpec, **overrides) -> PreprocessConfig:
    """The preprocessing a dataset calls for: intensity scale, RANSAC, sensor height and up."""
    from dataclasses import replace

    from leader.geometry.rectify import RectifyConfig

    r = spec.rectification
    rectify = RectifyConfig(ransac_iterations=r.ransac_iterations,
                            ransac_distance=r.distance_threshold_m, ransac_n=r.ransac_n,
                            sensor_height=r.sensor_height_m, sensor_up=r.sensor_up)
    return replace(PreprocessConfig(rectify=rectify, intensity_scale=1.0 / spec.intensity_max),
                   **overrides)
