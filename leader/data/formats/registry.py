"""Explicit registries mapping the names used in ``datasets/*.toml`` to the format functions.

* :data:`SCAN_READERS`: name -> ``read(path) -> Scan``
* :data:`GROUND_TRUTH_READERS`: name -> ``read(path) -> (timestamps int64 (N,), poses (N, 4, 4))``
* :data:`FORMAT_MODULES`: name -> the module with the layout's path helpers
* :data:`SENSORS`: name -> the module with the sensor's constants
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType

from leader.data.formats import ground_truth_h5, hdl32e, nclt, oxford
from leader.data.formats.base import F64, I64, PathLike, Scan


def _nclt_csv_poses(path: PathLike) -> tuple[I64, F64]:
    gt = nclt.read_groundtruth_csv(path)
    return gt.utimes, gt.poses


def _oxford_ins_poses(path: PathLike) -> tuple[I64, F64]:
    ins = oxford.read_ins_csv(path)
    return ins.timestamps, ins.poses


SCAN_READERS: dict[str, Callable[[PathLike], Scan]] = {
    "nclt_sync_bin": nclt.read_velodyne_sync,
    "oxford_bin": oxford.read_velodyne_bin,
    "oxford_png": oxford.read_png_scan,
}

GROUND_TRUTH_READERS: dict[str, Callable[[PathLike], tuple[I64, F64]]] = {
    "sgloc_h5": ground_truth_h5.read_sgloc_h5,
    "qeoxford_h5": ground_truth_h5.read_qeoxford_h5,
    "nclt_csv": _nclt_csv_poses,
    "oxford_ins_csv": _oxford_ins_poses,  # INS poses: sensor poses need oxford.sensor_poses_*
}

FORMAT_MODULES: dict[str, ModuleType] = {"nclt": nclt, "oxford": oxford}

SENSORS: dict[str, ModuleType] = {"hdl32e": hdl32e}

__all__ = ["FORMAT_MODULES", "GROUND_TRUTH_READERS", "SCAN_READERS", "SENSORS", "Scan"]
