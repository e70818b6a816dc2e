"""Semantic classes, city objects, and the merged triangle soup that rays are cast into.

A :class:`Scene` is what every ray-casting backend consumes: float64 vertices, int64 faces and,
per triangle, the id of the object it belongs to, that object's semantic class and material
reflectivity. Objects are concatenated in order, so object ``o`` owns the contiguous triangle
range ``face_start_o[o]:face_start_o[o + 1]``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import trimesh
from numpy.typing import NDArray

from leader.errors import GeometryError

F64 = NDArray[np.float64]


class Semantic(IntEnum):
    """Semantic class of a surface (stored as uint8)."""

    UNLABELED = 0
    GROUND = 1
    ROAD = 2
    SIDEWALK = 3
    BUILDING = 4
    VEGETATION = 5  # leaves, crowns, shrubs: unreliable for relocalization (paper, Sec. supp.)
    TRUNK = 6
    POLE = 7
    SIGN = 8
    CAR = 9
    WALL = 10
    FENCE = 11
    CONSTRUCTION = 12  # containers and crane of a construction site


@dataclass
class CityObject:
    """One mesh with one semantic class and one material.

    ``static`` surfaces never change between scans of one season (ground, buildings, poles);
    ``movable`` objects may be moved between seasons (parked cars). ``attrs`` keeps the
    parameters the object was built from (position, yaw, sizes) so seasons can rebuild it.
    """

    name: str
    semantic: Semantic
    reflectivity: float
    mesh: trimesh.Trimesh
    static: bool = True
    movable: bool = False
    attrs: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not 0.0 <= self.reflectivity <= 1.0:
            raise GeometryError(f"CityObject {self.name}: reflectivity {self.reflectivity} "
                                "outside [0, 1]")


def mesh_digest(mesh: trimesh.Trimesh) -> str:
    """SHA-256 of the vertex and face arrays (determinism checks)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()


@dataclass
class Scene:
    """Merged triangle soup with per-triangle object id, semantic class and reflectivity."""

    vertices_v3: F64
    faces_f3: NDArray[np.int64]
    object_id_f: NDArray[np.int32]
    semantic_f: NDArray[np.uint8]
    reflectivity_f: F64
    object_names: list[str]
    object_semantic_o: NDArray[np.uint8]
    object_static_o: NDArray[np.bool_]
    object_movable_o: NDArray[np.bool_]
    face_start_o: NDArray[np.int64]  # (O + 1,) triangle offsets of the objects
    normals_f3: F64 = field(init=False, repr=False)
    plane_d_f: F64 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        tri = self.vertices_v3[self.faces_f3]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        self.normals_f3 = n / np.maximum(norm, 1e-300)
        self.plane_d_f = np.einsum("fi,fi->f", self.normals_f3, tri[:, 0])

    @property
    def n_triangles(self) -> int:
        return len(self.faces_f3)

    @property
    def n_objects(self) -> int:
        return len(self.object_names)

    def object_faces(self, obj: int) -> slice:
        return slice(int(self.face_start_o[obj]), int(self.face_start_o[obj + 1]))

    def to_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices_v3, self.faces_f3, process=False)

    def digest(self) -> str:
        h = hashlib.sha256()
        for arr in (self.vertices_v3, self.faces_f3, self.object_id_f, self.semantic_f,
                    self.reflectivity_f):
            h.update(np.ascontiguousarray(arr).tobytes())
        return h.hexdigest()

    @classmethod
    def from_objects(cls, objects: list[CityObject]) -> Scene:
        """Concatenate object meshes (empty meshes are kept as zero-triangle objects)."""
        verts, faces, counts = [], [], []
        offset = 0
        for obj in objects:
            v = np.asarray(obj.mesh.vertices, dtype=np.float64)
            f = np.asarray(obj.mesh.faces, dtype=np.int64)
            verts.append(v)
            faces.append(f + offset)
            counts.append(len(f))
            offset += len(v)
        counts_o = np.asarray(counts, dtype=np.int64)
        ids = np.repeat(np.arange(len(objects), dtype=np.int32), counts_o)
        sem = np.array([int(o.semantic) for o in objects], dtype=np.uint8)
        refl = np.array([o.reflectivity for o in objects], dtype=np.float64)
        return cls(
            vertices_v3=np.vstack(verts) if verts else np.zeros((0, 3)),
            faces_f3=np.vstack(faces) if faces else np.zeros((0, 3), np.int64),
            object_id_f=ids,
            semantic_f=sem[ids],
            reflectivity_f=refl[ids],
            object_names=[o.name for o in objects],
            object_semantic_o=sem,
            object_static_o=np.array([o.static for o in objects], dtype=bool),
            object_movable_o=np.array([o.movable for o in objects], dtype=bool),
            face_start_o=np.concatenate([[0], np.cumsum(counts_o)]).astype(np.int64),
        )
