"""Declarative dataset specs: ``datasets/<name>.toml`` -> :class:`DatasetSpec`.

A spec names the published train/test split, the sensor, the frame rate, the on-disk layout
(which format module and which files), the ground-truth source, the extrinsics, the intensity
scale and the ground-rectification RANSAC settings. Adding a dataset is adding one toml file
(usable at once by path) and one line in :data:`REGISTRY` (a test checks that every file in
``datasets/`` is registered); a new on-disk layout also needs a format module in
``leader.data.formats`` and its entries in that package's registries.

Paths in a spec are templates relative to a dataset root given at run time; ``{sequence}`` is
the only placeholder.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from leader.data.formats.base import F64, I64, Scan
from leader.data.formats.registry import (
    FORMAT_MODULES,
    GROUND_TRUTH_READERS,
    SCAN_READERS,
    SENSORS,
)
from leader.errors import ConfigError
from leader.geometry import se3
from leader.geometry.rectify import UP_TURNS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

DATASETS_DIR = Path(__file__).resolve().parents[2] / "datasets"

#: Built-in specs: name -> file in DATASETS_DIR.
REGISTRY: dict[str, str] = {
    "nclt": "nclt.toml",
    "oxford": "oxford.toml",
    "qeoxford": "qeoxford.toml",
    "synthetic-nclt": "synthetic-nclt.toml",
    "synthetic-oxford": "synthetic-oxford.toml",
}

PAIRINGS = ("exact", "nearest", "interpolate")


@dataclass(frozen=True)
class ExtrinsicSpec:
    """A rigid transform parent->child as x, y, z (m) and roll, pitch, yaw (rad), R = Rz Ry Rx."""

    name: str
    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]
    description: str = ""

    def pose(self) -> F64:
        return se3.pose_from_xyzrpy(*self.xyz_m, *self.rpy_rad)


@dataclass(frozen=True)
class LayoutSpec:
    """Where the files of a sequence live, relative to the dataset root."""

    format: str
    sequence_dir: str
    scan_dir: str
    scan_format: str
    scan_suffix: str
    train_split_file: str
    test_split_file: str
    pose_stats_file: str
    scan_timestamps_file: str = ""


@dataclass(frozen=True)
class GroundTruthSpec:
    """The ground-truth file of every sequence and how scans pair with its rows."""

    source: str
    file: str
    format: str
    frame: str
    pairing: str
    apply_extrinsic: str = ""
    raw_file: str = ""
    raw_format: str = ""


@dataclass(frozen=True)
class RectificationSpec:
    """Ground-plane RANSAC of the ground rectification (supplementary eqs. rot_plane..rectify)."""

    ransac_iterations: int
    distance_threshold_m: float = 0.1
    ransac_n: int = 3
    sensor_height_m: float = 1.8  # Patchwork++ prior: LiDAR height above the ground
    sensor_up: str = "+z"  # the sensor frame's up axis: "-z" for z-down frames (NCLT, Oxford)


@dataclass(frozen=True)
class DatasetSpec:
    """A dataset as declared in its toml file."""

    name: str
    description: str
    sensor: str
    frame_rate_hz: float
    intensity_max: float
    synthetic: bool
    train: tuple[str, ...]
    test: tuple[str, ...]
    layout: LayoutSpec
    ground_truth: GroundTruthSpec
    rectification: RectificationSpec
    extrinsics: dict[str, ExtrinsicSpec] = field(default_factory=dict)
    source: Path | None = None

    @property
    def sequences(self) -> tuple[str, ...]:
        return self.train + self.test

    def split(self, which: Literal["train", "test"]) -> tuple[str, ...]:
        if which not in ("train", "test"):
            raise ConfigError(f"{self.name}: split: expected 'train' or 'test', got {which!r}")
        return self.train if which == "train" else self.test

    def sequence_dir(self, root: str | Path, sequence: str) -> Path:
        return Path(root) / self.layout.sequence_dir.format(sequence=sequence)

    def scan_dir(self, root: str | Path, sequence: str) -> Path:
        return self.sequence_dir(root, sequence) / self.layout.scan_dir.format(sequence=sequence)

    def scan_path(self, root: str | Path, sequence: str, timestamp: int) -> Path:
        return self.scan_dir(root, sequence) / f"{int(timestamp)}{self.layout.scan_suffix}"

    def ground_truth_path(self, root: str | Path, sequence: str) -> Path:
        return self.sequence_dir(root, sequence) / self.ground_truth.file.format(sequence=sequence)

    def split_path(self, root: str | Path, which: Literal["train", "test"]) -> Path:
        self.split(which)
        name = self.layout.train_split_file if which == "train" else self.layout.test_split_file
        return Path(root) / name

    def pose_stats_path(self, root: str | Path) -> Path:
        return Path(root) / self.layout.pose_stats_file

    def read_scan(self, path: str | Path) -> Scan:
        return SCAN_READERS[self.layout.scan_format](path)

    def read_ground_truth(self, root: str | Path, sequence: str) -> tuple[I64, F64]:
        """(timestamps, poses) of a sequence, the named extrinsic applied on the right if any."""
        ts, poses = GROUND_TRUTH_READERS[self.ground_truth.format](
            self.ground_truth_path(root, sequence))
        if self.ground_truth.apply_extrinsic:
            poses = poses @ self.extrinsics[self.ground_truth.apply_extrinsic].pose()
        return ts, poses


# --- loading --------------------------------------------------------------------------------------


class _Table:
    """A toml table being consumed: typed access, and unknown keys rejected at the end."""

    def __init__(self, data: Any, file: Path, prefix: str) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{file}: {prefix or 'document'}: expected a table, got {data!r}")
        self.data, self.file, self.prefix, self.used = data, file, prefix, set()

    def where(self, key: str) -> str:
        return f"{self.file}: {self.prefix + '.' if self.prefix else ''}{key}"

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise ConfigError(f"{self.where(key)}: expected {_kind_name(kind)}, missing")
            return default
        value = self.data[key]
        if isinstance(value, bool) and bool not in _as_tuple(kind):
            value = None  # toml booleans are ints in Python: reject them for numbers
        if not isinstance(value, kind):
            raise ConfigError(f"{self.where(key)}: expected {_kind_name(kind)}, "
                              f"got {self.data[key]!r}")
        return float(value) if kind in (float, (int, float)) else value

    def table(self, key: str) -> _Table:
        self.used.add(key)
        return _Table(self.data.get(key, {}), self.file, f"{self.prefix}.{key}".strip("."))

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ConfigError(f"{self.where(unknown[0])}: unknown key (known: {sorted(self.used)})")


def _as_tuple(kind: type | tuple[type, ...]) -> tuple[type, ...]:
    return kind if isinstance(kind, tuple) else (kind,)


def _kind_name(kind: type | tuple[type, ...]) -> str:
    return " or ".join(k.__name__ for k in _as_tuple(kind))


def _check(ok: bool, where: str, expected: str, got: Any) -> None:
    if not ok:
        raise ConfigError(f"{where}: expected {expected}, got {got!r}")


def _template(t: _Table, key: str, default: Any = ...) -> str:
    value = t.get(key, str, default)
    try:
        value.format(sequence="x")
    except (KeyError, IndexError, ValueError):
        _check(False, t.where(key), "a path template whose only placeholder is {sequence}", value)
    _check(not value.startswith("/") and ".." not in Path(value).parts, t.where(key),
           "a path relative to the dataset root", value)
    return value


def _names(t: _Table, key: str) -> tuple[str, ...]:
    names = t.get(key, list)
    _check(all(isinstance(n, str) and n and not any(c.isspace() for c in n) for n in names),
           t.where(key), "a list of sequence names without spaces", names)
    _check(len(set(names)) == len(names), t.where(key), "each name once", names)
    return tuple(names)


def _registry_key(t: _Table, key: str, registry: dict[str, Any], default: Any = ...) -> str:
    value = t.get(key, str, default)
    _check(value in registry or (value == "" and default == ""), t.where(key),
           f"one of {sorted(registry)}", value)
    return value


def _split(t: _Table) -> tuple[tuple[str, ...], tuple[str, ...]]:
    train, test = _names(t, "train"), _names(t, "test")
    _check(bool(train) and bool(test), t.where("train/test"), "non-empty splits", (train, test))
    overlap = sorted(set(train) & set(test))
    _check(not overlap, t.where("test"), "no sequence in both train and test", overlap)
    t.finish()
    return train, test


def _layout(t: _Table) -> LayoutSpec:
    spec = LayoutSpec(
        format=_registry_key(t, "format", FORMAT_MODULES),
        sequence_dir=_template(t, "sequence_dir"),
        scan_dir=_template(t, "scan_dir"),
        scan_format=_registry_key(t, "scan_format", SCAN_READERS),
        scan_suffix=t.get("scan_suffix", str),
        train_split_file=_template(t, "train_split_file"),
        test_split_file=_template(t, "test_split_file"),
        pose_stats_file=_template(t, "pose_stats_file"),
        scan_timestamps_file=_template(t, "scan_timestamps_file", ""),
    )
    _check(spec.scan_suffix.startswith("."), t.where("scan_suffix"), "an extension like '.bin'",
           spec.scan_suffix)
    t.finish()
    return spec


def _ground_truth(t: _Table, extrinsics: dict[str, ExtrinsicSpec]) -> GroundTruthSpec:
    spec = GroundTruthSpec(
        source=t.get("source", str),
        file=_template(t, "file"),
        format=_registry_key(t, "format", GROUND_TRUTH_READERS),
        frame=t.get("frame", str),
        pairing=t.get("pairing", str),
        apply_extrinsic=t.get("apply_extrinsic", str, ""),
        raw_file=_template(t, "raw_file", ""),
        raw_format=_registry_key(t, "raw_format", GROUND_TRUTH_READERS, ""),
    )
    _check(spec.pairing in PAIRINGS, t.where("pairing"), f"one of {list(PAIRINGS)}", spec.pairing)
    _check(spec.apply_extrinsic in ("", *extrinsics), t.where("apply_extrinsic"),
           f"'' or one of {sorted(extrinsics)}", spec.apply_extrinsic)
    _check(bool(spec.raw_file) == bool(spec.raw_format), t.where("raw_file/raw_format"),
           "both or neither", (spec.raw_file, spec.raw_format))
    t.finish()
    return spec


def _triple(t: _Table, key: str) -> tuple[float, float, float]:
    values = t.get(key, list)
    _check(len(values) == 3 and all(isinstance(v, int | float) and not isinstance(v, bool)
                                    and np.isfinite(v) for v in values),
           t.where(key), "three finite numbers", values)
    return tuple(float(v) for v in values)  # type: ignore[return-value]


def _extrinsic(name: str, t: _Table) -> ExtrinsicSpec:
    has_deg, has_rad = "rpy_deg" in t.data, "rpy_rad" in t.data
    _check(has_deg != has_rad, t.where("rpy_deg/rpy_rad"), "exactly one of the two", t.data)
    rpy = _triple(t, "rpy_rad") if has_rad else tuple(np.deg2rad(_triple(t, "rpy_deg")).tolist())
    spec = ExtrinsicSpec(name, _triple(t, "xyz_m"), rpy, t.get("description", str, ""))
    t.finish()
    return spec


def _rectification(t: _Table) -> RectificationSpec:
    spec = RectificationSpec(
        ransac_iterations=t.get("ransac_iterations", int),
        distance_threshold_m=t.get("distance_threshold_m", (int, float), 0.1),
        ransac_n=t.get("ransac_n", int, 3),
        sensor_height_m=float(t.get("sensor_height_m", (int, float), 1.8)),
        sensor_up=t.get("sensor_up", str, "+z"),
    )
    _check(spec.sensor_up in UP_TURNS, t.where("sensor_up"), f"one of {sorted(UP_TURNS)}",
           spec.sensor_up)
    _check(0.2 <= spec.sensor_height_m <= 5.0, t.where("sensor_height_m"), "in [0.2, 5] m",
           spec.sensor_height_m)
    _check(spec.ransac_iterations >= 1, t.where("ransac_iterations"), ">= 1",
           spec.ransac_iterations)
    _check(spec.distance_threshold_m > 0, t.where("distance_threshold_m"), "> 0",
           spec.distance_threshold_m)
    _check(spec.ransac_n >= 3, t.where("ransac_n"), ">= 3", spec.ransac_n)
    t.finish()
    return spec


def _positive(t: _Table, key: str) -> float:
    value = t.get(key, (int, float))
    _check(value > 0 and np.isfinite(value), t.where(key), "a positive number", value)
    return value


def parse_spec(data: dict[str, Any], file: Path) -> DatasetSpec:
    """Validate a parsed toml document; errors name the file, the field and the expectation."""
    top = _Table(data, file, "")
    ext_table = top.table("extrinsics")
    extrinsics = {name: _extrinsic(name, ext_table.table(name)) for name in ext_table.data}
    ext_table.finish()
    name = top.get("name", str)
    _check(bool(name) and not any(c.isspace() for c in name), top.where("name"),
           "a name without spaces", name)
    train, test = _split(top.table("split"))
    spec = DatasetSpec(
        name=name,
        description=top.get("description", str, ""),
        sensor=_registry_key(top, "sensor", SENSORS),
        frame_rate_hz=_positive(top, "frame_rate_hz"),
        intensity_max=_positive(top, "intensity_max"),
        synthetic=top.get("synthetic", bool),
        train=train,
        test=test,
        layout=_layout(top.table("layout")),
        ground_truth=_ground_truth(top.table("ground_truth"), extrinsics),
        rectification=_rectification(top.table("rectification")),
        extrinsics=extrinsics,
        source=file,
    )
    top.finish()
    return spec


def spec_path(name_or_path: str | Path) -> Path:
    """The toml file of a registered name, or the given path."""
    if isinstance(name_or_path, str) and name_or_path in REGISTRY:
        return DATASETS_DIR / REGISTRY[name_or_path]
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.is_file():
        return path
    raise ConfigError(f"dataset spec: expected a registered name {sorted(REGISTRY)} or an "
                      f"existing .toml file, got {str(name_or_path)!r}")


def load_spec(name_or_path: str | Path) -> DatasetSpec:
    """Load and validate a dataset spec by registered name or by path."""
    path = spec_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    return parse_spec(data, path)
