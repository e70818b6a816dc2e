"""Mesh primitives as plain (vertices, faces) arrays, and a builder that merges them.

Every primitive is closed and wound counter-clockwise seen from outside, so face normals point
outwards. Building with numpy arrays instead of one ``trimesh.Trimesh`` per part keeps city
generation fast; :class:`MeshBuilder` makes a single Trimesh per city object at the end.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]
Part = tuple[F64, np.ndarray]  # (V, 3) float64 vertices, (F, 3) int64 faces

# Unit cube corners (x, y, z in {-1, 1}) and its 12 outward triangles.
_CUBE_V = np.array(
    [[x, y, z] for z in (-1.0, 1.0) for y in (-1.0, 1.0) for x in (-1.0, 1.0)], dtype=np.float64
)
_CUBE_F = np.array(
    [
        [0, 2, 1], [1, 2, 3],  # bottom (z = -1), facing down
        [4, 5, 6], [5, 7, 6],  # top
        [0, 1, 4], [1, 5, 4],  # y = -1
        [2, 6, 3], [3, 6, 7],  # y = +1
        [0, 4, 2], [2, 4, 6],  # x = -1
        [1, 3, 5], [3, 7, 5],  # x = +1
    ],
    dtype=np.int64,
)


def _yaw_matrix(yaw: float) -> F64:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def box(center_3: ArrayLike, half_3: ArrayLike, yaw: float = 0.0) -> Part:
    """Box with half extents ``half_3`` rotated by ``yaw`` about z around its centre."""
    v = _CUBE_V * np.asarray(half_3, dtype=np.float64)
    v = v @ _yaw_matrix(yaw).T + np.asarray(center_3, dtype=np.float64)
    return v, _CUBE_F.copy()


def box_z(center_xy: ArrayLike, half_xy: ArrayLike, z0: float, z1: float, yaw: float = 0.0) -> Part:
    """Box standing on z0 up to z1 with horizontal half extents ``half_xy``."""
    cx, cy = np.asarray(center_xy, dtype=np.float64)
    hx, hy = np.asarray(half_xy, dtype=np.float64)
    return box((cx, cy, (z0 + z1) / 2.0), (hx, hy, (z1 - z0) / 2.0), yaw)


def cylinder(center_xy: ArrayLike, radius: float, z0: float, z1: float, sections: int = 8) -> Part:
    """Closed vertical cylinder (prism with ``sections`` sides)."""
    a = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    ring = np.column_stack([np.cos(a), np.sin(a)]) * radius + np.asarray(center_xy, np.float64)
    bottom = np.column_stack([ring, np.full(sections, z0)])
    top = np.column_stack([ring, np.full(sections, z1)])
    cx, cy = np.asarray(center_xy, dtype=np.float64)
    v = np.vstack([bottom, top, [[cx, cy, z0], [cx, cy, z1]]])
    i = np.arange(sections)
    j = (i + 1) % sections
    side = np.vstack([np.column_stack([i, j, sections + j]), np.column_stack([i, sections + j,
                                                                             sections + i])])
    cap_b = np.column_stack([np.full(sections, 2 * sections), j, i])
    cap_t = np.column_stack([np.full(sections, 2 * sections + 1), sections + i, sections + j])
    return v, np.vstack([side, cap_b, cap_t]).astype(np.int64)


@lru_cache(maxsize=4)
def _unit_sphere(subdivisions: int) -> Part:
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)


def ellipsoid(center_3: ArrayLike, radii_3: ArrayLike, subdivisions: int = 1) -> Part:
    """Icosphere scaled to an axis-aligned ellipsoid (80 faces at subdivision 1)."""
    v, f = _unit_sphere(subdivisions)
    return v * np.asarray(radii_3, np.float64) + np.asarray(center_3, np.float64), f.copy()


def strip_prism(left_p2: ArrayLike, right_p2: ArrayLike, z_top_p: ArrayLike,
                z_bottom_p: ArrayLike) -> Part:
    """Closed prism between two polylines (a slab following a path, e.g. a sidewalk or wall).

    ``left_p2`` must lie to the left of ``right_p2`` when walking along the path.
    """
    L = np.asarray(left_p2, np.float64)
    R = np.asarray(right_p2, np.float64)
    zt = np.asarray(z_top_p, np.float64)
    zb = np.asarray(z_bottom_p, np.float64)
    P = len(L)
    v = np.vstack([np.column_stack([L, zt]), np.column_stack([R, zt]),
                   np.column_stack([L, zb]), np.column_stack([R, zb])])
    lt, rt, lb, rb = (np.arange(P) + k * P for k in range(4))
    faces = []
    for a, b in ((rt, lt), (lb, rb), (lt, lb), (rb, rt)):  # top, bottom, left, right
        faces.append(np.column_stack([a[:-1], a[1:], b[1:]]))
        faces.append(np.column_stack([a[:-1], b[1:], b[:-1]]))
    for k in (0, P - 1):  # end caps
        sign = -1 if k == 0 else 1
        quad = [lt[k], rt[k], rb[k], lb[k]][::sign]
        faces.append(np.array([[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]))
    return v, np.vstack(faces).astype(np.int64)


def polyline_offsets(path_p2: ArrayLike, offset_left: float, offset_right: float) -> tuple[F64,
                                                                                        F64]:
    """Two polylines at signed lateral offsets from ``path_p2`` (positive = left of travel)."""
    p = np.asarray(path_p2, np.float64)
    d = np.gradient(p, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    n = np.column_stack([-d[:, 1], d[:, 0]])
    return p + offset_left * n, p + offset_right * n


class MeshBuilder:
    """Accumulates parts and returns one Trimesh (no vertex merging: parts stay separate)."""

    def __init__(self) -> None:
        self._verts: list[F64] = []
        self._faces: list[np.ndarray] = []
        self._n = 0

    def add(self, part: Part) -> MeshBuilder:
        v, f = part
        self._verts.append(v)
        self._faces.append(f + self._n)
        self._n += len(v)
        return self

    def extend(self, parts: list[Part]) -> MeshBuilder:
        for part in parts:
            self.add(part)
        return self

    @property
    def empty(self) -> bool:
        return self._n == 0

    def build(self) -> trimesh.Trimesh:
        if self.empty:
            return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64),
                                   process=False)
        return trimesh.Trimesh(np.vstack(self._verts), np.vstack(self._faces), process=False)


def merge(parts: list[Part]) -> trimesh.Trimesh:
    """One Trimesh from a list of parts."""
    return MeshBuilder().extend(parts).build()
