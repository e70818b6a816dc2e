"""Builders of the small city objects: trees, shrubs, poles, signs, cars, walls, fences, and the
parts of a construction site. Every builder places its object on the terrain (base at the ground
height under it, foundations sunk a little so no gap shows) and returns CityObjects whose
``attrs`` record how to rebuild them (seasons move cars and change trees this way).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from synth.world.scene import CityObject, Semantic
from synth.world.shapes import Part, box, box_z, cylinder, ellipsoid, merge
from synth.world.terrain import Terrain

F64 = NDArray[np.float64]
SINK = 0.3  # metres that foundations reach below the ground


def ground_under(terrain: Terrain, xy_n2: ArrayLike) -> float:
    """Lowest ground height under a set of footprint points (the object's base)."""
    return float(terrain.mesh_height(np.asarray(xy_n2, dtype=np.float64).reshape(-1, 2)).min())


def _footprint(xy: ArrayLike, half_l: float, half_w: float, yaw: float) -> F64:
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1], [0, 0]]) * [half_l, half_w]
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(xy, dtype=np.float64)


# ----------------------------------------------------------------------------- vegetation


def tree(name: str, attrs: dict, terrain: Terrain) -> list[CityObject]:
    """Trunk cylinder + crown ellipsoid (or bare branches when ``attrs['leaves']`` is False).

    attrs: xy, trunk_height, trunk_radius, crown_radii (rx, ry, rz), leaves, reflectivity.
    """
    xy = np.asarray(attrs["xy"], dtype=np.float64)
    base = ground_under(terrain, _footprint(xy, attrs["trunk_radius"], attrs["trunk_radius"], 0))
    top = base + attrs["trunk_height"]
    rx, ry, rz = attrs["crown_radii"]
    trunk = merge([cylinder(xy, attrs["trunk_radius"], base - SINK, top + 0.3 * rz, sections=7)])
    objs = [CityObject(f"{name}_trunk", Semantic.TRUNK, 0.22, trunk, True, False,
                       {**attrs, "kind": "trunk"})]
    centre = (xy[0], xy[1], top + 0.7 * rz)
    if attrs.get("leaves", True):
        crown = merge([ellipsoid(centre, (rx, ry, rz))])
    else:
        crown = merge(_bare_branches(xy, top, (rx, ry, rz), attrs.get("branch_yaw", 0.0)))
    objs.append(CityObject(f"{name}_crown", Semantic.VEGETATION, attrs["reflectivity"], crown,
                           False, False, {**attrs, "kind": "tree"}))
    return objs


def _bare_branches(xy: F64, top: float, radii: tuple, yaw0: float) -> list[Part]:
    """Leafless crown: a few horizontal branches at two heights and a leader shoot."""
    rx, _, rz = radii
    parts = [cylinder(xy, 0.06, top, top + 1.6 * rz, sections=5)]
    for k in range(4):
        yaw = yaw0 + k * np.pi / 2 + (0.4 if k % 2 else 0.0)
        z = top + (0.5 if k % 2 else 1.0) * rz
        c = xy + 0.45 * rx * np.array([np.cos(yaw), np.sin(yaw)])
        parts.append(box((c[0], c[1], z), (0.45 * rx, 0.05, 0.05), yaw))
    return parts


def shrub(name: str, attrs: dict, terrain: Terrain) -> CityObject:
    """Low ellipsoid bush; attrs: xy, radii (rx, ry, rz), reflectivity."""
    xy = np.asarray(attrs["xy"], dtype=np.float64)
    rx, ry, rz = attrs["radii"]
    base = ground_under(terrain, _footprint(xy, rx * 0.5, ry * 0.5, 0))
    mesh = merge([ellipsoid((xy[0], xy[1], base + 0.7 * rz), (rx, ry, rz))])
    return CityObject(name, Semantic.VEGETATION, attrs["reflectivity"], mesh, False, False,
                      {**attrs, "kind": "shrub"})


def hedge(name: str, p0: ArrayLike, p1: ArrayLike, terrain: Terrain, height: float = 1.2
          ) -> CityObject:
    """Row of box segments (about 4 m each) following the ground."""
    parts = _run_boxes(p0, p1, terrain, 0.5, height, 4.0)
    return CityObject(name, Semantic.VEGETATION, 0.3, merge(parts), False, False,
                      {"kind": "hedge"})


# ----------------------------------------------------------------------------- street furniture


def street_light(name: str, xy: ArrayLike, yaw: float, terrain: Terrain, height: float = 7.0
                 ) -> CityObject:
    """Pole with an arm towards ``yaw`` and a lamp head."""
    xy = np.asarray(xy, dtype=np.float64)
    base = ground_under(terrain, xy)
    d = np.array([np.cos(yaw), np.sin(yaw)])
    arm_c = xy + 0.8 * d
    lamp_c = xy + 1.5 * d
    parts = [cylinder(xy, 0.09, base - SINK, base + height, sections=6),
             box((arm_c[0], arm_c[1], base + height - 0.15), (0.8, 0.04, 0.04), yaw),
             box((lamp_c[0], lamp_c[1], base + height - 0.3), (0.35, 0.18, 0.1), yaw)]
    return CityObject(name, Semantic.POLE, 0.5, merge(parts), True, False,
                      {"kind": "street_light", "xy": xy.tolist(), "yaw": yaw})


def sign(name: str, xy: ArrayLike, yaw: float, terrain: Terrain) -> list[CityObject]:
    """Sign post (pole) and a retro-reflective plate facing ``yaw``."""
    xy = np.asarray(xy, dtype=np.float64)
    base = ground_under(terrain, xy)
    post = merge([cylinder(xy, 0.04, base - SINK, base + 2.6, sections=6)])
    c = xy + 0.06 * np.array([np.cos(yaw), np.sin(yaw)])
    plate = merge([box((c[0], c[1], base + 2.25), (0.02, 0.32, 0.32), yaw)])
    attrs = {"kind": "sign", "xy": xy.tolist(), "yaw": yaw}
    return [CityObject(f"{name}_post", Semantic.POLE, 0.45, post, True, False, attrs),
            CityObject(f"{name}_plate", Semantic.SIGN, 0.92, plate, True, False, attrs)]


def bollard(name: str, xy: ArrayLike, terrain: Terrain) -> CityObject:
    xy = np.asarray(xy, dtype=np.float64)
    base = ground_under(terrain, xy)
    mesh = merge([cylinder(xy, 0.12, base - SINK, base + 0.9, sections=6)])
    return CityObject(name, Semantic.POLE, 0.4, mesh, True, False,
                      {"kind": "bollard", "xy": xy.tolist()})


def monument(name: str, xy: ArrayLike, terrain: Terrain, rng: np.random.Generator) -> CityObject:
    """Pedestal with a statue block: the one landmark of an otherwise empty square."""
    xy = np.asarray(xy, dtype=np.float64)
    base = ground_under(terrain, _footprint(xy, 2.0, 2.0, 0.0))
    h = float(rng.uniform(1.0, 2.0))
    parts = [cylinder(xy, 2.0, base - SINK, base + 0.6, sections=12),
             box_z(xy, (0.6, 0.6), base + 0.6, base + 0.6 + h + 2.0,
                   float(rng.uniform(0, np.pi)))]
    return CityObject(name, Semantic.WALL, 0.35, merge(parts), True, False,
                      {"kind": "monument", "xy": xy.tolist()})


def bench(name: str, xy: ArrayLike, yaw: float, terrain: Terrain) -> CityObject:
    xy = np.asarray(xy, dtype=np.float64)
    base = ground_under(terrain, _footprint(xy, 0.9, 0.3, yaw))
    parts = [box_z(xy, (0.9, 0.25), base + 0.4, base + 0.47, yaw),
             box_z(xy - 0.25 * np.array([-np.sin(yaw), np.cos(yaw)]), (0.9, 0.03), base + 0.47,
                   base + 0.9, yaw),
             box_z(xy, (0.8, 0.2), base - SINK, base + 0.4, yaw)]
    return CityObject(name, Semantic.WALL, 0.3, merge(parts), False, True,
                      {"kind": "bench", "xy": xy.tolist(), "yaw": yaw})


# ----------------------------------------------------------------------------- cars


def car(name: str, attrs: dict, terrain: Terrain) -> CityObject:
    """Parked car: body, cabin and four wheels; attrs: xy, yaw, length, width, height, refl."""
    xy = np.asarray(attrs["xy"], dtype=np.float64)
    yaw, L, W, H = attrs["yaw"], attrs["length"], attrs["width"], attrs["height"]
    base = ground_under(terrain, _footprint(xy, L / 2, W / 2, yaw)) - 0.03
    fwd = np.array([np.cos(yaw), np.sin(yaw)])
    left = np.array([-fwd[1], fwd[0]])
    cab_c = xy - 0.08 * L * fwd
    parts = [box_z(xy, (L / 2, W / 2), base + 0.3, base + 0.62 * H, yaw),
             box_z(cab_c, (0.27 * L, 0.45 * W), base + 0.62 * H, base + H, yaw)]
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = xy + sx * (L / 2 - 0.75) * fwd + sy * (W / 2 - 0.12) * left
            parts.append(box_z(c, (0.32, 0.11), base, base + 0.62, yaw))
    return CityObject(name, Semantic.CAR, attrs["reflectivity"], merge(parts), False, True,
                      {**attrs, "kind": "car"})


def random_car_attrs(xy: ArrayLike, yaw: float, rng: np.random.Generator) -> dict:
    length = float(rng.uniform(3.9, 5.0))
    return {"xy": [float(v) for v in xy], "yaw": float(yaw), "length": length,
            "width": float(rng.uniform(1.7, 1.95)), "height": float(rng.uniform(1.4, 1.75)),
            "reflectivity": float(rng.uniform(0.1, 0.8))}


# ----------------------------------------------------------------------------- walls, fences


def _run_boxes(p0: ArrayLike, p1: ArrayLike, terrain: Terrain, thickness: float, height: float,
               piece: float) -> list[Part]:
    """Boxes along p0 -> p1, each at most ``piece`` long and standing on its lowest ground."""
    p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    length = float(np.linalg.norm(p1 - p0))
    if length < 1e-6:
        return []
    yaw = float(np.arctan2(*(p1 - p0)[::-1]))
    n = max(int(np.ceil(length / piece)), 1)
    parts = []
    for k in range(n):
        a, b = p0 + (p1 - p0) * k / n, p0 + (p1 - p0) * (k + 1) / n
        g = ground_under(terrain, np.stack([a, b, (a + b) / 2]))
        parts.append(box_z((a + b) / 2, (length / n / 2, thickness / 2), g - SINK, g + height,
                           yaw))
    return parts


def wall(name: str, p0: ArrayLike, p1: ArrayLike, terrain: Terrain, height: float = 2.0,
         reflectivity: float = 0.35) -> CityObject:
    """Stepped masonry wall (0.3 m thick) following the ground in pieces of 6 m."""
    parts = _run_boxes(p0, p1, terrain, 0.3, height, 6.0)
    return CityObject(name, Semantic.WALL, reflectivity, merge(parts), True, False,
                      {"kind": "wall", "p0": list(map(float, p0)), "p1": list(map(float, p1))})


def fence(name: str, p0: ArrayLike, p1: ArrayLike, terrain: Terrain, height: float = 1.8,
          static: bool = True, post_spacing: float = 2.5) -> CityObject:
    """Posts every ``post_spacing`` metres joined by two thin rails."""
    p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    length = float(np.linalg.norm(p1 - p0))
    n = max(int(np.ceil(length / post_spacing)), 1)
    yaw = float(np.arctan2(*(p1 - p0)[::-1]))
    parts: list[Part] = []
    for k in range(n + 1):
        q = p0 + (p1 - p0) * k / n
        g = ground_under(terrain, q)
        parts.append(box_z(q, (0.04, 0.04), g - SINK, g + height, yaw))
    for k in range(n):
        a, b = p0 + (p1 - p0) * k / n, p0 + (p1 - p0) * (k + 1) / n
        g = ground_under(terrain, np.stack([a, b]))
        for z in (0.35, height - 0.15):
            parts.append(box_z((a + b) / 2, (length / n / 2, 0.02), g + z - 0.04, g + z + 0.04,
                               yaw))
    return CityObject(name, Semantic.FENCE, 0.4, merge(parts), static, False,
                      {"kind": "fence", "p0": p0.tolist(), "p1": p1.tolist()})


# ----------------------------------------------------------------------------- construction


def container(name: str, xy: ArrayLike, yaw: float, terrain: Terrain, stacked: int = 1,
              reflectivity: float = 0.55) -> CityObject:
    """ISO 20 ft container(s): 6.06 x 2.44 x 2.59 m, optionally stacked."""
    xy = np.asarray(xy, dtype=np.float64)
    base = ground_under(terrain, _footprint(xy, 3.03, 1.22, yaw))
    parts = [box_z(xy, (3.03, 1.22), base + k * 2.6 - (0.05 if k == 0 else 0.0),
                   base + k * 2.6 + 2.59, yaw) for k in range(stacked)]
    return CityObject(name, Semantic.CONSTRUCTION, reflectivity, merge(parts), False, True,
                      {"kind": "container", "xy": xy.tolist(), "yaw": yaw})


def crane(name: str, xy: ArrayLike, yaw: float, terrain: Terrain, height: float = 28.0,
          jib: float = 24.0) -> CityObject:
    """Tower crane: a lattice mast of four chords and ties, a jib, counter-jib and weight."""
    xy = np.asarray(xy, dtype=np.float64)
    base = ground_under(terrain, _footprint(xy, 1.0, 1.0, 0.0))
    parts: list[Part] = [box_z(xy, (2.0, 2.0), base - SINK, base + 0.8)]  # footing
    for sx in (-0.8, 0.8):
        for sy in (-0.8, 0.8):
            parts.append(box_z(xy + np.array([sx, sy]), (0.07, 0.07), base, base + height))
    for z in np.arange(base + 4.0, base + height, 4.0):
        for c, h in [((0, -0.8), (0.8, 0.04)), ((0, 0.8), (0.8, 0.04)),
                     ((-0.8, 0), (0.04, 0.8)), ((0.8, 0), (0.04, 0.8))]:
            parts.append(box_z(xy + np.asarray(c), h, z - 0.04, z + 0.04))
    d = np.array([np.cos(yaw), np.sin(yaw)])
    top = base + height
    parts += [box_z(xy + d * (jib / 2 - 1), (jib / 2, 0.6), top, top + 1.2, yaw),
              box_z(xy - d * 5.0, (4.0, 0.8), top, top + 0.8, yaw),
              box_z(xy - d * 8.0, (1.0, 1.0), top - 1.5, top + 0.8, yaw),
              box_z(xy, (1.0, 1.0), top + 1.2, top + 5.0),  # apex
              box_z(xy + d * 1.5, (0.8, 0.9), top - 2.2, top, yaw)]  # cab
    return CityObject(name, Semantic.CONSTRUCTION, 0.6, merge(parts), False, False,
                      {"kind": "crane", "xy": xy.tolist(), "yaw": yaw})
