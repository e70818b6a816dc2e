"""Ground heights of the synthetic world on a regular grid.

The grid is the single source of truth for the ground: :meth:`Terrain.to_mesh` triangulates
exactly these samples with the same diagonal MuJoCo uses for its height fields (from sample
(r, c) to (r + 1, c + 1)), so a vehicle driving on a MuJoCo ``hfield`` built by
:meth:`Terrain.to_mujoco_hfield` and the ray-cast ground mesh are the same surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from leader.errors import GeometryError

F64 = NDArray[np.float64]


@dataclass
class Terrain:
    """Heights ``heights_hw[row, col]`` at world (origin_x + col * cell, origin_y + row * cell)."""

    heights_hw: np.ndarray
    origin_xy: tuple[float, float]
    cell_size: float

    def __post_init__(self) -> None:
        self.heights_hw = np.asarray(self.heights_hw, dtype=np.float64)
        if self.heights_hw.ndim != 2 or min(self.heights_hw.shape) < 2:
            raise GeometryError(f"Terrain.heights_hw: expected (H>=2, W>=2), got "
                                f"{self.heights_hw.shape}")
        if not self.cell_size > 0:
            raise GeometryError(f"Terrain.cell_size: expected > 0, got {self.cell_size}")
        self.origin_xy = (float(self.origin_xy[0]), float(self.origin_xy[1]))

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights_hw.shape  # type: ignore[return-value]

    @property
    def extent_xy(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) covered by the grid."""
        h, w = self.shape
        x0, y0 = self.origin_xy
        return x0, y0, x0 + (w - 1) * self.cell_size, y0 + (h - 1) * self.cell_size

    def _cell_coords(self, xy_n2: ArrayLike) -> tuple[np.ndarray, np.ndarray, F64, F64]:
        """Cell indices (r, c) and fractional offsets (fy, fx) in [0, 1]; clamped to the grid."""
        xy = np.asarray(xy_n2, dtype=np.float64).reshape(-1, 2)
        h, w = self.shape
        u = np.clip((xy[:, 0] - self.origin_xy[0]) / self.cell_size, 0.0, w - 1.0)
        v = np.clip((xy[:, 1] - self.origin_xy[1]) / self.cell_size, 0.0, h - 1.0)
        c = np.minimum(np.floor(u).astype(np.int64), w - 2)
        r = np.minimum(np.floor(v).astype(np.int64), h - 2)
        return r, c, u - c, v - r

    def height(self, xy_n2: ArrayLike) -> F64:
        """Bilinear ground height at (N, 2) world points (clamped outside the grid)."""
        r, c, fx, fy = self._cell_coords(xy_n2)
        H = self.heights_hw
        top = H[r, c] * (1 - fx) + H[r, c + 1] * fx
        bot = H[r + 1, c] * (1 - fx) + H[r + 1, c + 1] * fx
        return top * (1 - fy) + bot * fy

    def mesh_height(self, xy_n2: ArrayLike) -> F64:
        """Height of the triangulated surface of :meth:`to_mesh` (what rays and MuJoCo hit).

        Differs from :meth:`height` by at most |h_xy| * cell^2 / 4 inside a cell.
        """
        r, c, fx, fy = self._cell_coords(xy_n2)
        H = self.heights_hw
        h00, h01, h11, h10 = H[r, c], H[r, c + 1], H[r + 1, c + 1], H[r + 1, c]
        lower = fx >= fy  # triangle (r,c),(r,c+1),(r+1,c+1)
        z_lower = h00 + fx * (h01 - h00) + fy * (h11 - h01)
        z_upper = h00 + fy * (h10 - h00) + fx * (h11 - h10)
        return np.where(lower, z_lower, z_upper)

    def gradient(self, xy_n2: ArrayLike) -> F64:
        """(N, 2) gradient (dh/dx, dh/dy) of the bilinear surface."""
        r, c, fx, fy = self._cell_coords(xy_n2)
        H = self.heights_hw
        dx = ((H[r, c + 1] - H[r, c]) * (1 - fy) + (H[r + 1, c + 1] - H[r + 1, c]) * fy)
        dy = ((H[r + 1, c] - H[r, c]) * (1 - fx) + (H[r + 1, c + 1] - H[r, c + 1]) * fx)
        return np.stack([dx, dy], axis=1) / self.cell_size

    def normal(self, xy_n2: ArrayLike) -> F64:
        """(N, 3) upward unit normals of the bilinear surface."""
        g = self.gradient(xy_n2)
        n = np.column_stack([-g[:, 0], -g[:, 1], np.ones(len(g))])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def vertices_n3(self) -> F64:
        """Grid samples as (H*W, 3) vertices, row-major (index = row * W + col)."""
        h, w = self.shape
        xs = self.origin_xy[0] + np.arange(w) * self.cell_size
        ys = self.origin_xy[1] + np.arange(h) * self.cell_size
        X, Y = np.meshgrid(xs, ys)
        return np.column_stack([X.ravel(), Y.ravel(), self.heights_hw.ravel()])

    def faces_f3(self) -> np.ndarray:
        """Two counter-clockwise (upward) triangles per cell, diagonal (r,c)-(r+1,c+1)."""
        h, w = self.shape
        r, c = np.meshgrid(np.arange(h - 1), np.arange(w - 1), indexing="ij")
        i00 = (r * w + c).ravel()
        i01, i10, i11 = i00 + 1, i00 + w, i00 + w + 1
        lower = np.column_stack([i00, i01, i11])
        upper = np.column_stack([i00, i11, i10])
        return np.stack([lower, upper], axis=1).reshape(-1, 3).astype(np.int64)

    def to_mesh(self) -> trimesh.Trimesh:
        """Triangulation of exactly this grid (2 (H-1)(W-1) faces, normals pointing up)."""
        return trimesh.Trimesh(self.vertices_n3(), self.faces_f3(), process=False)

    def to_mujoco_hfield(self) -> dict:
        """Parameters of an equivalent MuJoCo height field.

        Returns ``nrow``, ``ncol``, ``size`` (radius_x, radius_y, elevation_z, base_z),
        ``pos`` (geom position, world) and ``data`` (nrow*ncol values in [0, 1], row-major,
        row = y). MuJoCo places row 0 at y = pos_y - radius_y and column 0 at
        x = pos_x - radius_x, and splits cells with the same diagonal as :meth:`to_mesh`.
        """
        h, w = self.shape
        lo, hi = float(self.heights_hw.min()), float(self.heights_hw.max())
        span = max(hi - lo, 1e-6)
        rx, ry = (w - 1) * self.cell_size / 2.0, (h - 1) * self.cell_size / 2.0
        return {
            "nrow": h,
            "ncol": w,
            "size": (rx, ry, span, 1.0),
            "pos": (self.origin_xy[0] + rx, self.origin_xy[1] + ry, lo),
            "data": ((self.heights_hw - lo) / span).ravel(),
        }


def _smooth_noise(shape: tuple[int, int], scale_cells: float, rng: np.random.Generator) -> F64:
    """Zero-mean, unit-std noise with correlation length ``scale_cells`` (Fourier filtered)."""
    white = rng.normal(size=shape)
    ky = np.fft.fftfreq(shape[0])[:, None]
    kx = np.fft.rfftfreq(shape[1])[None, :]
    filt = np.exp(-0.5 * (kx**2 + ky**2) * (2 * np.pi * scale_cells) ** 2)
    field = np.fft.irfft2(np.fft.rfft2(white) * filt, s=shape)
    std = field.std()
    return field / std if std > 0 else field


def generate_terrain(
    extent_xy: tuple[float, float, float, float],
    cell_size: float,
    seed: int,
    slope: float = 0.01,
    hill_amplitude: float = 2.0,
    hill_scale: float = 150.0,
    bump_amplitude: float = 0.15,
    bump_scale: float = 12.0,
) -> Terrain:
    """Gentle ground: a planar slope, smooth hills and small bumps, deterministic in ``seed``.

    ``extent_xy`` is (x_min, y_min, x_max, y_max); the grid covers it (rounded up to cells).
    """
    x0, y0, x1, y1 = extent_xy
    w = int(np.ceil((x1 - x0) / cell_size)) + 1
    h = int(np.ceil((y1 - y0) / cell_size)) + 1
    rng = np.random.default_rng(seed)
    direction = rng.uniform(0, 2 * np.pi)
    X, Y = np.meshgrid(np.arange(w) * cell_size, np.arange(h) * cell_size)
    heights = slope * (np.cos(direction) * X + np.sin(direction) * Y)
    heights = heights + hill_amplitude * _smooth_noise((h, w), hill_scale / cell_size, rng)
    heights = heights + bump_amplitude * _smooth_noise((h, w), bump_scale / cell_size, rng)
    return Terrain(heights - heights.mean(), (float(x0), float(y0)), float(cell_size))
