"""Byte-deterministic ``.npz`` files, written atomically.

``numpy.savez`` stamps every member with the current time, so two identical datasets would
differ in their bytes; here members carry a fixed date (1980-01-01), are stored uncompressed
and keep the order given. ``numpy.load`` reads the result.
"""

from __future__ import annotations

import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from leader.io import atomic_open

_DATE = (1980, 1, 1, 0, 0, 0)


def write_npz(path: str | Path, arrays: Mapping[str, ArrayLike]) -> None:
    """Write ``arrays`` (name -> array, no object arrays) to ``path`` atomically."""
    with atomic_open(path, "wb") as handle, zipfile.ZipFile(handle, "w",
                                                            zipfile.ZIP_STORED) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_DATE)
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file, loaded eagerly."""
    with np.load(path, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}
