"""Configuration dataclasses shared by preprocessing, the model and inference."""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import asdict, dataclass, fields
from typing import Any, TypeVar

from leader.errors import ConfigError

T = TypeVar("T")

# Voxel grids (leader.geometry.grids): the paper's cylindrical Spatial Transformation, or plain
# Cartesian voxels for its "w/o ST" ablation (Table 3).
GRID_KINDS = ("cylindrical", "cartesian")


@dataclass(frozen=True)
class ProjectionConfig:
    """Spatial transformation parameters (paper eq. geo_proj and the voxelization after it).

    ``azimuth_bins`` is L_x = 2*pi*s/delta, so the scale is s = L_x * delta / (2*pi).
    ``grid`` "cartesian" voxelizes the rectified (x, y, z) with the same delta instead (no
    projection, no cyclic axis; ``azimuth_bins`` is then unused).
    """

    voxel_size: float = 0.2
    azimuth_bins: int = 1024
    min_range: float = 1.0
    max_range: float = 100.0
    grid: str = "cylindrical"

    def __post_init__(self) -> None:
        if self.grid not in GRID_KINDS:
            raise ConfigError(f"grid: expected one of {GRID_KINDS}, got {self.grid!r}")
        if not self.voxel_size > 0:
            raise ConfigError(f"voxel_size: expected > 0, got {self.voxel_size}")
        if self.azimuth_bins < 2:
            raise ConfigError(f"azimuth_bins: expected >= 2, got {self.azimuth_bins}")
        if not 0 <= self.min_range < self.max_range:
            raise ConfigError(
                f"min_range/max_range: expected 0 <= min < max, got {self.min_range}, "
                f"{self.max_range}"
            )

    @property
    def scale(self) -> float:
        """s of eq. geo_proj: metres of projected azimuth per radian."""
        return self.azimuth_bins * self.voxel_size / (2.0 * math.pi)


def to_dict(config: Any) -> dict[str, Any]:
    """Plain-dict form of a (nested) config dataclass, for JSON files next to results."""
    return asdict(config)


def from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Build ``cls`` from a (nested) dict, the inverse of :func:`to_dict`.

    Nested dataclass fields are built recursively and lists become tuples where the field is a
    tuple; unknown keys are rejected with a clear message.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{cls.__name__}: expected a mapping, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = set(data) - known
    if unknown:
        raise ConfigError(f"{cls.__name__}: unknown keys {sorted(unknown)}")
    hints = typing.get_type_hints(cls)
    return cls(**{k: _convert(hints.get(k), v) for k, v in data.items()})


def _convert(hint: Any, value: Any) -> Any:
    if isinstance(hint, type) and dataclasses.is_dataclass(hint) and isinstance(value, dict):
        return from_dict(hint, value)
    origin = typing.get_origin(hint)
    if (origin is tuple or hint is tuple) and isinstance(value, list):
        return tuple(value)
    return value
