"""Ray casting into a :class:`synth.world.scene.Scene` through interchangeable backends.

``make_backend(name, scene)`` picks one from the explicit registry ``BACKENDS``:

- ``"open3d"`` (default, fastest): ``open3d.t.geometry.RaycastingScene`` (Embree inside).
- ``"trimesh"``: trimesh's Embree intersector (``embreex``), ``intersects_id``.
- ``"mujoco"``: ``mj_multiRay`` on the scene loaded as MuJoCo mesh geoms.

All three return :class:`RayHits` in float64 and agree on the triangle ids, so the scene's
per-triangle labels apply to every backend. Conventions shared by all backends:

- Directions are normalised first, so ``range_n`` is the metric distance along the ray.
- Origins are one per ray (N, 3), one for all rays (3,), or one per group (G, 3) of N / G
  consecutive rays (a spinning sensor: one origin per firing column), so that no backend
  has to repeat an origin N / G times.
- The engines work in float32 (Open3D and Embree vertices, MuJoCo mesh vertices). To keep
  that from costing precision at city scale, vertices are stored relative to a local origin
  (the scene centre; for MuJoCo each geom's own centre), and with ``refine=True`` (default)
  the range is recomputed in float64 from the hit triangle's plane:
  t = (d_f - n_f . o) / (n_f . u). A refined range is only accepted within 0.2 mm + 1e-5 t of
  the engine's, so a wrong triangle id can never move a point far.
- ``normal_n3`` is the hit triangle's geometric normal (from its winding, pointing out of the
  closed primitives of the city), not flipped towards the ray.

MuJoCo specifics (measured with mujoco 4.0.1): rays hit the actual mesh triangles, not the
convex hull used for collisions (a ray into the notch of a U-shaped mesh passes through), so
the scene does not need convex decomposition; it is cut into spatial tiles of at most
``tile_size`` metres, one mesh geom each (MuJoCo's per-call cost grows with the geom count).
Meshes are loaded with shell inertia (open surfaces such as the ground have no volume).
``mj_multiRay`` casts from one origin, so rays are grouped by origin. Directions exactly along
a coordinate axis can miss a mesh geom in 4.0.1: such rays are cast twice, once with their zero
components set to 1e-12, and the nearer hit is kept. MuJoCo reports no triangle id; it is found
by locating the hit point among the hit geom's triangles (an xy grid hash of triangle boxes).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.errors import GeometryError
from synth.sensor.kernels import finish_hits_kernel, pack_rays_kernel
from synth.world.scene import Scene

F64 = NDArray[np.float64]


@dataclass
class RayHits:
    """First hits of N rays: range (np.inf = miss), triangle id (-1 = miss) and the cosine
    between ray and normal (n . u, 0 for misses; its sign tells the side hit)."""

    range_n: F64
    tri_id_n: NDArray[np.int64]
    cos_n: F64
    normals_f3: F64 = field(repr=False)  # the scene's, for normal_n3

    @property
    def hit_n(self) -> NDArray[np.bool_]:
        return self.tri_id_n >= 0

    @property
    def normal_n3(self) -> F64:
        """Normal of each hit triangle (0 for misses)."""
        if len(self.normals_f3) == 0:
            return np.zeros((len(self.tri_id_n), 3))
        normals = np.take(self.normals_f3, self.tri_id_n, axis=0, mode="clip")
        normals[~self.hit_n] = 0.0
        return normals


class RaycastBackend(Protocol):
    """What the sensor model needs from a ray caster."""

    name: str
    scene: Scene

    def cast(self, origins_n3: ArrayLike, dirs_n3: ArrayLike, max_range: float = np.inf,
             unit: bool = False) -> RayHits:
        """First hits; ``unit=True`` promises unit directions (skips normalising)."""
        ...


def available_threads() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _prepare(origins_n3: ArrayLike, dirs_n3: ArrayLike, unit: bool = False) -> tuple[F64, F64]:
    """float64 origins (G, 3), each shared by N / G consecutive rays, and unit directions."""
    o = np.asarray(origins_n3, dtype=np.float64)
    d = np.asarray(dirs_n3, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3:
        raise GeometryError(f"cast: dirs_n3 must be (N, 3), got {d.shape}")
    o = o.reshape(1, 3) if o.shape == (3,) else o
    if o.ndim != 2 or o.shape[1] != 3 or len(o) == 0 or len(d) % len(o):
        raise GeometryError(f"cast: origins must be (3,), (N, 3) or (G, 3) with G dividing N "
                            f"= {len(d)}; got {o.shape}")
    if not unit:
        norm = np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
        if not np.all(norm > 0):
            raise GeometryError("cast: zero-length ray direction")
        d = d / norm
    return o, d


def per_ray(o_g3: F64, n: int) -> F64:
    """(N, 3) origins from the (G, 3) group origins of :func:`_prepare`."""
    if len(o_g3) == 1:
        return np.broadcast_to(o_g3, (n, 3))
    return np.repeat(o_g3, n // len(o_g3), axis=0)


def finish_hits(scene: Scene, o_g3: F64, u_n3: F64, t_raw: NDArray[np.floating],
                tri: NDArray[np.integer], max_range: float, refine: bool) -> RayHits:
    """Common tail of every backend: float64 refinement, max range, cosines (one compiled
    pass, :func:`synth.sensor.kernels.finish_hits_kernel`)."""
    n = len(u_n3)
    t_n, tri_n, cos_n = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n)
    if scene.n_triangles == 0:
        tri = np.full(n, -1, dtype=np.int64)
    finish_hits_kernel(np.ascontiguousarray(t_raw), np.ascontiguousarray(tri),
                       np.ascontiguousarray(o_g3),
                       np.ascontiguousarray(u_n3), scene.normals_f3, scene.plane_d_f,
                       float(max_range), bool(refine), t_n, tri_n, cos_n)
    return RayHits(t_n, tri_n, cos_n, scene.normals_f3)


def _scene_offset(scene: Scene) -> F64:
    if scene.n_triangles == 0:
        return np.zeros(3)
    return 0.5 * (scene.vertices_v3.min(axis=0) + scene.vertices_v3.max(axis=0))


# ----------------------------------------------------------------------------- open3d


class Open3DBackend:
    """``open3d.t.geometry.RaycastingScene`` with UInt32 triangle indices."""

    name = "open3d"

    def __init__(self, scene: Scene, threads: int | None = None, refine: bool = True) -> None:
        import open3d as o3d  # heavy import, only when this backend is used

        self.scene, self.refine = scene, refine
        self.threads = threads if threads is not None else available_threads()
        self.offset = _scene_offset(scene)
        self._o3c = o3d.core
        self._rs = o3d.t.geometry.RaycastingScene(nthreads=self.threads)
        if scene.n_triangles:
            verts = np.ascontiguousarray(scene.vertices_v3 - self.offset, dtype=np.float32)
            faces = np.ascontiguousarray(scene.faces_f3, dtype=np.uint32)
            self._rs.add_triangles(o3d.core.Tensor(verts), o3d.core.Tensor(faces))

    def cast(self, origins_n3: ArrayLike, dirs_n3: ArrayLike, max_range: float = np.inf,
             unit: bool = False) -> RayHits:
        o, u = _prepare(origins_n3, dirs_n3, unit)
        rays = np.empty((len(u), 6), dtype=np.float32)
        pack_rays_kernel(np.ascontiguousarray(o), np.ascontiguousarray(u), self.offset, rays)
        ans = self._rs.cast_rays(self._o3c.Tensor.from_numpy(rays), nthreads=self.threads)
        # UInt32 ids read as int32: Open3D's INVALID_ID 0xFFFFFFFF becomes -1 (ids < 2^31)
        tri = ans["primitive_ids"].numpy().view(np.int32)
        return finish_hits(self.scene, o, u, ans["t_hit"].numpy(), tri, max_range, self.refine)


# ----------------------------------------------------------------------------- trimesh


class TrimeshBackend:
    """trimesh's Embree (embreex) intersector, first hit per ray."""

    name = "trimesh"

    def __init__(self, scene: Scene, refine: bool = True) -> None:
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        self.scene, self.refine = scene, refine
        self.offset = _scene_offset(scene)
        mesh = trimesh.Trimesh(scene.vertices_v3 - self.offset, scene.faces_f3, process=False)
        self._ray = RayMeshIntersector(mesh)

    def cast(self, origins_n3: ArrayLike, dirs_n3: ArrayLike, max_range: float = np.inf,
             unit: bool = False) -> RayHits:
        o, u = _prepare(origins_n3, dirs_n3, unit)
        t = np.full(len(u), np.inf)
        tri = np.full(len(u), -1, dtype=np.int64)
        if self.scene.n_triangles:
            o_local = per_ray(o - self.offset, len(u))
            index_tri, index_ray, loc = self._ray.intersects_id(
                o_local, u, multiple_hits=False, return_locations=True)
            index_ray = np.asarray(index_ray, dtype=np.int64)
            t[index_ray] = np.linalg.norm(loc - o_local[index_ray], axis=1)
            tri[index_ray] = index_tri
        return finish_hits(self.scene, o, u, t, tri, max_range, self.refine)


# ----------------------------------------------------------------------------- mujoco


class TriangleLocator:
    """Finds which of a geom's triangles contains a surface point (for MuJoCo hits).

    Triangles are registered in every cell of an xy grid that their bounding box touches;
    a point's candidates are the triangles of its cell that belong to the hit geom and whose
    plane passes within ``plane_tol`` of it; among those the one with the smallest
    plane distance + distance outside the triangle wins.
    """

    def __init__(self, scene: Scene, geom_of_face: NDArray[np.int64], cell: float = 0.5,
                 plane_tol: float = 2e-4) -> None:
        self.scene, self.cell, self.plane_tol = scene, cell, plane_tol
        self.geom_of_face = geom_of_face
        tri = scene.vertices_v3[scene.faces_f3]
        lo = np.floor(tri[:, :, :2].min(axis=1) / cell - 1e-6).astype(np.int64)
        hi = np.floor(tri[:, :, :2].max(axis=1) / cell + 1e-6).astype(np.int64)
        self.origin = lo.min(axis=0) if len(lo) else np.zeros(2, np.int64)
        lo, hi = lo - self.origin, hi - self.origin
        self.nx = int(hi[:, 0].max() + 2) if len(hi) else 1
        span = hi - lo + 1
        count = span[:, 0] * span[:, 1]
        face = np.repeat(np.arange(len(tri)), count)
        k = np.arange(len(face)) - np.repeat(np.cumsum(count) - count, count)
        key = (lo[face, 1] + k // span[face, 0]) * self.nx + lo[face, 0] + k % span[face, 0]
        order = np.argsort(key, kind="stable")
        self.key, self.face = key[order], face[order]
        # Outward in-plane edge normals and offsets: inside <=> max_i(en_i . p - eo_i) <= 0.
        n = scene.normals_f3[:, None, :]
        en = np.cross(np.roll(tri, -1, axis=1) - tri, n)
        en /= np.maximum(np.linalg.norm(en, axis=2, keepdims=True), 1e-300)
        self.edge_n, self.edge_o = en, np.einsum("fij,fij->fi", en, tri)

    def locate(self, pts_n3: F64, geom_n: NDArray[np.int64]) -> NDArray[np.int64]:
        """Triangle id per point (-1 if no candidate)."""
        c = np.floor(pts_n3[:, :2] / self.cell).astype(np.int64) - self.origin
        key = c[:, 1] * self.nx + c[:, 0]
        start = np.searchsorted(self.key, key, side="left")
        cnt = np.searchsorted(self.key, key, side="right") - start
        pt = np.repeat(np.arange(len(pts_n3)), cnt)
        cand = self.face[np.repeat(start - (np.cumsum(cnt) - cnt), cnt) + np.arange(cnt.sum())]
        s = self.scene
        keep = self.geom_of_face[cand] == geom_n[pt]
        pt, cand = pt[keep], cand[keep]
        p = pts_n3[pt]
        plane = np.abs(np.einsum("ij,ij->i", s.normals_f3[cand], p) - s.plane_d_f[cand])
        keep = plane <= self.plane_tol
        pt, cand, p, plane = pt[keep], cand[keep], p[keep], plane[keep]
        outside = (np.einsum("ikj,ij->ik", self.edge_n[cand], p) - self.edge_o[cand]).max(axis=1)
        # nearest plane wins, penalised by how far outside the triangle the point falls (a hit
        # at the foot of a curb lies inside the curb face too, only a little off its plane)
        outside = plane + np.maximum(outside, 0.0)
        out = np.full(len(pts_n3), -1, dtype=np.int64)
        if len(pt) == 0:
            return out
        seg = np.flatnonzero(np.concatenate([[True], pt[1:] != pt[:-1]]))  # pt is sorted
        best = np.minimum.reduceat(outside, seg)
        is_best = outside == np.repeat(best, np.diff(np.append(seg, len(pt))))
        first = np.flatnonzero(is_best)
        first = first[np.concatenate([[True], pt[first][1:] != pt[first][:-1]])]
        out[pt[first]] = cand[first]
        return out


def _group_by_origin(o_g3: F64, n: int) -> list[tuple[F64, NDArray[np.int64] | slice]]:
    """(origin, ray indices) per distinct origin of the (G, 3) group origins of N rays."""
    if len(o_g3) == 1:
        return [(o_g3[0], slice(None))]
    uniq, inverse = np.unique(o_g3, axis=0, return_inverse=True)
    inverse = np.repeat(inverse.reshape(-1), n // len(o_g3))
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(uniq) + 1))
    return [(uniq[k], order[bounds[k]:bounds[k + 1]]) for k in range(len(uniq))]


class MujocoBackend:
    """``mj_multiRay`` on the scene cut into spatial tiles of mesh geoms."""

    name = "mujoco"

    def __init__(self, scene: Scene, tile_size: float = 64.0, refine: bool = True) -> None:
        import mujoco

        if scene.n_triangles == 0:
            raise GeometryError("MujocoBackend: the scene has no triangles")
        self.scene, self.refine, self._mj = scene, refine, mujoco
        self.geom_of_face = self._tiles(scene, tile_size)
        self.model = self._build(scene, self.geom_of_face)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.locator = TriangleLocator(scene, self.geom_of_face)

    @staticmethod
    def _tiles(scene: Scene, tile_size: float) -> NDArray[np.int64]:
        centroid = scene.vertices_v3[scene.faces_f3].mean(axis=1)
        key = np.floor(centroid[:, :2] / tile_size).astype(np.int64)
        _, geom = np.unique(key, axis=0, return_inverse=True)
        return geom.reshape(-1).astype(np.int64)

    def _build(self, scene: Scene, geom_of_face: NDArray[np.int64]):  # -> mujoco.MjModel
        mj = self._mj
        spec = mj.MjSpec()
        order = np.argsort(geom_of_face, kind="stable")
        bounds = np.searchsorted(geom_of_face[order], np.arange(geom_of_face.max() + 2))
        for g in range(len(bounds) - 1):
            faces = scene.faces_f3[order[bounds[g]:bounds[g + 1]]]
            used, inv = np.unique(faces, return_inverse=True)
            verts = scene.vertices_v3[used]
            centre = 0.5 * (verts.min(axis=0) + verts.max(axis=0))
            if len(verts) < 4:  # MuJoCo wants 4 vertices: add an unused one
                verts = np.vstack([verts, verts.mean(axis=0) + 1e-3 * scene.normals_f3[
                    order[bounds[g]]]])
            mesh = spec.add_mesh()
            mesh.name = f"tile{g}"
            mesh.inertia = mj.mjtMeshInertia.mjMESH_INERTIA_SHELL
            mesh.uservert = (verts - centre).astype(np.float32).ravel().tolist()
            mesh.userface = inv.reshape(-1).astype(np.int32).tolist()
            geom = spec.worldbody.add_geom()
            geom.type = mj.mjtGeom.mjGEOM_MESH
            geom.meshname = mesh.name
            geom.pos = centre
            geom.contype, geom.conaffinity = 0, 0
        return spec.compile()

    def _multi_ray(self, origin_3: F64, u_m3: F64, cutoff: float) -> tuple[F64, NDArray]:
        n = len(u_m3)
        geom = np.full(n, -1, dtype=np.int32)
        dist = np.full(n, -1.0)
        vec = np.ascontiguousarray(u_m3, dtype=np.float64).reshape(-1)
        self._mj.mj_multiRay(self.model, self.data, np.ascontiguousarray(origin_3), vec, None, 1,
                             -1, geom, dist, None, n, cutoff)
        return dist, geom

    def _cast_one_origin(self, origin_3: F64, u_m3: F64, cutoff: float) -> tuple[F64, NDArray]:
        dist, geom = self._multi_ray(origin_3, u_m3, cutoff)
        axis = (u_m3 == 0.0).sum(axis=1) >= 2  # exactly along an axis: the 4.0.1 miss bug
        if axis.any():
            nudged = np.where(u_m3[axis] == 0.0, 1e-12, u_m3[axis])
            d2, g2 = self._multi_ray(origin_3, nudged, cutoff)
            d1 = dist[axis]
            better = (d2 >= 0) & ((d1 < 0) | (d2 < d1))
            dist[np.flatnonzero(axis)[better]] = d2[better]
            geom[np.flatnonzero(axis)[better]] = g2[better]
        return dist, geom

    def cast(self, origins_n3: ArrayLike, dirs_n3: ArrayLike, max_range: float = np.inf,
             unit: bool = False) -> RayHits:
        o, u = _prepare(origins_n3, dirs_n3, unit)
        cutoff = float(max_range) if np.isfinite(max_range) else 1e9
        dist = np.full(len(u), -1.0)
        geom = np.full(len(u), -1, dtype=np.int64)
        o_n3 = per_ray(o, len(u))
        for origin, idx in _group_by_origin(o, len(u)):
            dist[idx], geom[idx] = self._cast_one_origin(origin, u[idx], cutoff)
        hit = dist >= 0
        tri = np.full(len(u), -1, dtype=np.int64)
        pts = o_n3[hit] + dist[hit, None] * u[hit]
        tri[hit] = self.locator.locate(pts, geom[hit])
        t = np.where(hit, dist, np.inf)
        return finish_hits(self.scene, o, u, t, tri, max_range, self.refine)


DEFAULT_BACKEND = "open3d"
BACKENDS: dict[str, Callable[..., RaycastBackend]] = {
    "open3d": Open3DBackend,
    "trimesh": TrimeshBackend,
    "mujoco": MujocoBackend,
}


def make_backend(name: str, scene: Scene, **options: object) -> RaycastBackend:
    """Backend ``name`` ("open3d", "trimesh" or "mujoco") built on ``scene``."""
    if name not in BACKENDS:
        raise GeometryError(f"raycast backend: unknown {name!r}, expected one of "
                            f"{sorted(BACKENDS)}")
    return BACKENDS[name](scene, **options)
