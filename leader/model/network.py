"""LeaderNet: RPGE encoder + multi-head max regressor, with named size presets."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import torch
from torch import nn

from leader.config import ProjectionConfig
from leader.errors import ConfigError
from leader.model.encoder import EncoderConfig, RPGEncoder
from leader.model.regressor import MultiHeadMaxRegressor, RegressorConfig
from leader.sparse import BatchedSpace, CoordinateSpace, SparseTensor


@dataclass(frozen=True)
class NetworkConfig:
    """Everything that fixes the network's shape and its input convention."""

    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    regressor: RegressorConfig = field(default_factory=RegressorConfig)
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    # Scene coordinates are predicted in units of this many metres (conditioning only).
    coordinate_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.projection.grid == "cartesian":  # Table 3 "w/o ST": nothing may wrap
            if self.encoder.cyclic:
                raise ConfigError("encoder.cyclic: the cartesian grid needs a non-cyclic "
                                  "encoder (make_config sets it)")
            return
        stride = self.encoder.total_stride
        if self.projection.azimuth_bins % stride:
            raise ConfigError(f"projection.azimuth_bins={self.projection.azimuth_bins} must be "
                              f"a multiple of the encoder stride {stride}")


PRESETS: dict[str, NetworkConfig] = {
    "full": NetworkConfig(),
    "tiny": NetworkConfig(
        encoder=EncoderConfig(stem_channels=(8, 16), stage_channels=(16, 16, 24, 32, 48),
                              out_channels=64, blocks_per_stage=1),
        regressor=RegressorConfig(width=64, heads=4, layers=2),
    ),
}


def make_config(preset: str = "full", **overrides: Any) -> NetworkConfig:
    """A preset, optionally with top-level fields replaced (e.g. ``coordinate_scale``).

    A cartesian ``projection`` gets the preset's encoder made non-cyclic (same widths).
    """
    if preset not in PRESETS:
        raise ConfigError(f"preset: expected one of {sorted(PRESETS)}, got {preset!r}")
    base = PRESETS[preset]
    projection = overrides.get("projection", base.projection)
    if projection.grid == "cartesian" and "encoder" not in overrides:
        overrides["encoder"] = replace(base.encoder, cyclic=False)
    return replace(base, **overrides)


@dataclass
class NetworkOutput:
    """Per encoder-output voxel: coordinates, scene coordinates (relative to the scene centre,
    metres), reliability u and the encoder features."""

    coords_m4: torch.Tensor
    xyz_m3: torch.Tensor
    u_m: torch.Tensor
    features_mc: torch.Tensor
    stride: int

    @property
    def batch_index(self) -> torch.Tensor:
        return self.coords_m4[:, 0]


class LeaderNet(nn.Module):
    """The full LEADER network (paper Fig. 2): encode -> regress."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = RPGEncoder(config.encoder)
        self.regressor = MultiHeadMaxRegressor(config.encoder.out_channels, config.regressor)

    def forward(self, x: SparseTensor) -> NetworkOutput:
        feats = self.encoder(x)
        out_n4 = self.regressor(feats.feats)
        return NetworkOutput(feats.coords, out_n4[:, :3] * self.config.coordinate_scale,
                             out_n4[:, 3], feats.feats, feats.stride)

    def make_input(self, coords: Sequence[torch.Tensor], feats: Sequence[torch.Tensor],
                   device: torch.device | str | None = None) -> SparseTensor:
        """Batch per-scan voxel coordinates (M, 3) and features (M, 3) into a SparseTensor."""
        return batch_scans(coords, feats, self.config.projection.azimuth_bins,
                           self.config.encoder.cyclic, device or self.device, self.dtype)

    def scan_space(self, coords_m3: torch.Tensor, device: torch.device | str | None = None
                   ) -> CoordinateSpace:
        """The coordinate space of one scan; keep it to reuse its neighbour maps (see
        :meth:`make_batch`)."""
        return scan_space(coords_m3, self.config.projection.azimuth_bins,
                          self.config.encoder.cyclic, device or self.device)

    def make_batch(self, spaces: Sequence[CoordinateSpace], feats: Sequence[torch.Tensor]
                   ) -> SparseTensor:
        """Batch scans whose spaces were made by :meth:`scan_space` (maps built once each)."""
        space = BatchedSpace(spaces)
        feats_nc = torch.cat([torch.as_tensor(f) for f in feats]).to(space.device, self.dtype)
        return SparseTensor(feats_nc[space.input_order], space, 1)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    @property
    def dtype(self) -> torch.dtype:
        return next(self.parameters()).dtype

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def scan_space(coords_m3: torch.Tensor, period: int, cyclic: bool, device: torch.device | str
               ) -> CoordinateSpace:
    """Space of one scan's (azimuth, radial, height) indices, batch index 0."""
    c = torch.as_tensor(coords_m3, dtype=torch.int64)
    coords_n4 = torch.cat([torch.zeros((c.shape[0], 1), dtype=torch.int64), c], dim=1)
    return CoordinateSpace(coords_n4.to(device), period if cyclic else None)


def batch_scans(coords: Sequence[torch.Tensor], feats: Sequence[torch.Tensor], period: int,
                cyclic: bool, device: torch.device | str, dtype: torch.dtype) -> SparseTensor:
    """Prefix each scan's (azimuth, radial, height) indices with its batch index."""
    rows = []
    for b, c in enumerate(coords):
        c = torch.as_tensor(c, dtype=torch.int64)
        rows.append(torch.cat([torch.full((c.shape[0], 1), b, dtype=torch.int64), c], dim=1))
    coords_n4 = torch.cat(rows).to(device)
    feats_nc = torch.cat([torch.as_tensor(f) for f in feats]).to(device=device, dtype=dtype)
    return SparseTensor.from_coords(coords_n4, feats_nc, period if cyclic else None)
