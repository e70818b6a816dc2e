"""Procedural city: terrain, roads, sidewalks, buildings, vegetation and street furniture.

``generate_city(params, seed)`` is deterministic: each component draws from its own generator
``np.random.default_rng([seed, component])``, so the same seed and parameters give identical
meshes, and changing one density (say, of cars) leaves the other components as they were.

The city is built to contain what makes LiDAR relocalization hard (paper, Sec. 1): repeated
facades and block layouts on a regular street grid (ambiguity), trees and shrubs (vegetation
is unreliable and changes with the seasons, see ``synth/world/seasons.py``), parked cars (move),
and open squares with few features.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from leader.errors import ConfigError
from synth.world import objects as ob
from synth.world.buildings import (
    LayoutParams,
    LotLayout,
    building_parts,
    random_layout,
    random_style,
)
from synth.world.roads import RoadEdge, RoadNetwork, RoadParams, generate_roads
from synth.world.scene import CityObject, Scene, Semantic
from synth.world.shapes import merge, polyline_offsets, strip_prism
from synth.world.terrain import Terrain, generate_terrain

F64 = NDArray[np.float64]

_CORNERS = ((-1, -1), (1, -1), (1, 1), (-1, 1))
COMPONENTS = {"roads": 1, "terrain": 2, "styles": 3, "blocks": 4, "trees": 5, "poles": 6,
              "cars": 7}


@dataclass(frozen=True)
class CityParams:
    """Size, layout and object densities of a city (metres, probabilities, per-metre rates)."""

    name: str = "tiny"
    size_xy: tuple[float, float] = (150.0, 150.0)
    block_size: float = 50.0
    street_width: float = 8.0
    avenue_width: float = 12.0
    avenue_every: int = 3
    sidewalk_width: float = 3.0
    curb_height: float = 0.15
    setback: float = 1.0
    terrain_margin: float = 40.0
    terrain_cell: float = 2.0
    terrain_slope: float = 0.01
    hill_amplitude: float = 1.0
    bump_amplitude: float = 0.08
    bend_fraction: float = 0.12
    remove_fraction: float = 0.06
    diagonal_fraction: float = 0.08
    square_fraction: float = 0.1
    park_fraction: float = 0.1
    repeat_fraction: float = 0.4  # building blocks that copy an earlier block's layout
    facade_styles: int = 6  # size of the city's facade palette (shared: repeated facades)
    relief_probability: float = 0.7
    balcony_probability: float = 0.3
    floors: tuple[int, int] = (2, 7)
    tower_floors: tuple[int, int] = (8, 15)
    tree_spacing: float = 11.0  # street trees, metres along each sidewalk (0 disables)
    tree_probability: float = 0.7
    park_tree_density: float = 0.004  # trees per square metre of park
    shrub_density: float = 0.006  # shrubs per square metre of park
    pole_spacing: float = 30.0  # street lights along each road side (0 disables)
    sign_probability: float = 0.5  # per junction approach
    car_density: float = 0.35  # occupancy of the 6.5 m parking slots along curbs
    wall_probability: float = 0.5
    terrain_seed: int | None = None  # override the seed of the terrain alone
    layout_seed: int | None = None  # override the seed of roads and blocks alone

    def __post_init__(self) -> None:
        if min(self.size_xy) < self.block_size:
            raise ConfigError(f"CityParams.size_xy: {self.size_xy} smaller than one block")
        for name in ("square_fraction", "park_fraction", "repeat_fraction", "car_density",
                     "tree_probability", "sign_probability", "relief_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"CityParams.{name}: expected in [0, 1], got "
                                  f"{getattr(self, name)}")

    @property
    def n_blocks(self) -> tuple[int, int]:
        return (max(round(self.size_xy[0] / self.block_size), 1),
                max(round(self.size_xy[1] / self.block_size), 1))

    def road_params(self) -> RoadParams:
        nbx, nby = self.n_blocks
        origin = (-nbx * self.block_size / 2, -nby * self.block_size / 2)
        return RoadParams(nbx, nby, self.block_size, origin, self.street_width,
                          self.avenue_width, self.avenue_every, self.bend_fraction,
                          self.remove_fraction, self.diagonal_fraction)


PRESETS: dict[str, CityParams] = {
    "tiny": CityParams(),
    "small": CityParams(name="small", size_xy=(400.0, 400.0), block_size=66.0),
    "paper": CityParams(name="paper", size_xy=(1500.0, 1500.0), block_size=75.0,
                        terrain_cell=4.0, terrain_margin=60.0, hill_amplitude=3.0,
                        relief_probability=0.5, balcony_probability=0.2, tree_spacing=14.0,
                        park_tree_density=0.002, shrub_density=0.002, pole_spacing=40.0),
}


def preset(name: str, **overrides: object) -> CityParams:
    """A preset ("tiny" ~150 m, "small" ~400 m, "paper" ~1.5 km) with optional overrides."""
    if name not in PRESETS:
        raise ConfigError(f"city preset: unknown {name!r}, expected one of {sorted(PRESETS)}")
    return replace(PRESETS[name], **overrides)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Lot:
    """The buildable rectangle of one block and what it was used for."""

    index: int
    kind: str  # "buildings" | "park" | "square"
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    @property
    def size(self) -> tuple[float, float]:
        return (self.x1 - self.x0, self.y1 - self.y0)


@dataclass
class City:
    """A generated city; ``bounds`` is [[x_min, y_min, z_min], [x_max, y_max, z_max]]."""

    params: CityParams
    seed: int
    terrain: Terrain
    roads: RoadNetwork
    objects: list[CityObject]
    bounds: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    season: int = 0
    lots: list[Lot] = field(default_factory=list)

    def scene(self) -> Scene:
        """All objects merged into one triangle soup (see :class:`synth.world.scene.Scene`)."""
        return Scene.from_objects(self.objects)

    def objects_of(self, *semantics: Semantic) -> list[CityObject]:
        return [o for o in self.objects if o.semantic in semantics]

    @property
    def n_triangles(self) -> int:
        return sum(len(o.mesh.faces) for o in self.objects)

    def update_bounds(self) -> None:
        lo = np.min([o.mesh.bounds[0] for o in self.objects if len(o.mesh.faces)], axis=0)
        hi = np.max([o.mesh.bounds[1] for o in self.objects if len(o.mesh.faces)], axis=0)
        self.bounds = np.stack([lo, hi])


def _rng(seed: int, component: str, override: int | None = None) -> np.random.Generator:
    return np.random.default_rng([override if override is not None else seed,
                                  COMPONENTS[component]])


def generate_city(params: CityParams, seed: int) -> City:
    """Build the whole city (see module docstring)."""
    layout_seed = params.layout_seed if params.layout_seed is not None else seed
    roads = generate_roads(params.road_params(), _rng(layout_seed, "roads"))
    terrain = _terrain(params, seed)
    objs = _ground(terrain, roads, params)
    objs += _sidewalks(terrain, roads, params)
    lots: list[Lot] = []
    objs += _blocks(terrain, roads, params, _rng(layout_seed, "styles"),
                    _rng(layout_seed, "blocks"), lots)
    objs += _street_trees(terrain, roads, params, _rng(seed, "trees"))
    objs += _poles_and_signs(terrain, roads, params, _rng(seed, "poles"))
    objs += _parked_cars(terrain, roads, params, _rng(seed, "cars"))
    city = City(params, seed, terrain, roads, objs, lots=lots)
    city.update_bounds()
    return city


def _terrain(params: CityParams, seed: int) -> Terrain:
    nbx, nby = params.n_blocks
    hx, hy = nbx * params.block_size / 2, nby * params.block_size / 2
    m = params.terrain_margin
    tseed = params.terrain_seed if params.terrain_seed is not None else seed
    return generate_terrain((-hx - m, -hy - m, hx + m, hy + m), params.terrain_cell,
                            int(np.random.default_rng([tseed, COMPONENTS["terrain"]])
                                .integers(2**31)),
                            slope=params.terrain_slope, hill_amplitude=params.hill_amplitude,
                            bump_amplitude=params.bump_amplitude)


# ----------------------------------------------------------------------------- ground, sidewalks


def _ground(terrain: Terrain, roads: RoadNetwork, p: CityParams) -> list[CityObject]:
    """The terrain grid split into road and ground triangles (together: exactly the grid).

    A triangle is road when its centroid lies on a carriageway or under the inner half of the
    sidewalk (the raised sidewalk hides the saw-tooth of the grid there).
    """
    v, f = terrain.vertices_n3(), terrain.faces_f3()
    centroids = v[f].mean(axis=1)[:, :2]
    is_road = roads.clearance(centroids) < p.sidewalk_width / 2
    out = []
    for name, sem, refl, mask in (("ground", Semantic.GROUND, 0.25, ~is_road),
                                  ("road", Semantic.ROAD, 0.1, is_road)):
        faces = f[mask]
        used, inverse = np.unique(faces, return_inverse=True)
        mesh = merge([(v[used], inverse.reshape(-1, 3))])
        out.append(CityObject(name, sem, refl, mesh, True, False, {"kind": name}))
    return out


def _resample(path_p2: F64, step: float) -> F64:
    """Polyline with extra vertices so no segment is longer than ``step``."""
    out = [path_p2[:1]]
    for a, b in itertools.pairwise(path_p2):
        n = max(math.ceil(float(np.linalg.norm(b - a)) / step), 1)
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.vstack(out)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the runs of True in a boolean array."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(padded)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def _sidewalks(terrain: Terrain, roads: RoadNetwork, p: CityParams) -> list[CityObject]:
    """Raised slabs (curb height) on both sides of every road, cut back at junctions."""
    out = []
    for e, edge in enumerate(roads.edges):
        path = _resample(edge.centerline_p2, 2.0)
        for side, tag in ((1.0, "L"), (-1.0, "R")):
            inner, outer = polyline_offsets(path, side * edge.width / 2,
                                            side * (edge.width / 2 + p.sidewalk_width))
            ok = ((roads.clearance(inner, exclude_edge=e) > 0.05)
                  & (roads.clearance(outer, exclude_edge=e) > 0.05))
            for k, (a, b) in enumerate(_runs(ok)):
                if b - a < 2:
                    continue
                hi = np.maximum(terrain.mesh_height(inner[a:b]), terrain.mesh_height(outer[a:b]))
                lo = np.minimum(terrain.mesh_height(inner[a:b]), terrain.mesh_height(outer[a:b]))
                left, right = (outer, inner) if side > 0 else (inner, outer)
                part = strip_prism(left[a:b], right[a:b], hi + p.curb_height, lo - ob.SINK)
                out.append(CityObject(f"sidewalk_{e}{tag}{k}", Semantic.SIDEWALK, 0.3,
                                      merge([part]), True, False, {"kind": "sidewalk"}))
    return out


# ----------------------------------------------------------------------------- blocks


def _edge_width(roads: RoadNetwork) -> dict[tuple[int, int], float]:
    out = {}
    for e in roads.edges:
        out[(e.a, e.b)] = out[(e.b, e.a)] = e.width
    return out


def _lots(roads: RoadNetwork, p: CityParams) -> list[tuple[float, float, float, float]]:
    """(x0, y0, x1, y1) of the buildable rectangle of every grid block."""
    nbx, nby = p.n_blocks
    widths = _edge_width(roads)
    nodes = roads.nodes_k2
    lots = []
    for j in range(nby):
        for i in range(nbx):
            a, b = j * (nbx + 1) + i, j * (nbx + 1) + i + 1
            c, d = a + nbx + 1, b + nbx + 1

            def inset(u: int, v: int) -> float:
                w = widths.get((u, v))
                return (w / 2 + p.sidewalk_width + p.setback) if w else p.setback

            lots.append((nodes[a, 0] + inset(a, c), nodes[a, 1] + inset(a, b),
                         nodes[b, 0] - inset(b, d), nodes[c, 1] - inset(c, d)))
    return lots


def _clear_of_roads(roads: RoadNetwork, pts_n2: F64, p: CityParams) -> bool:
    return bool(roads.clearance(pts_n2).min() > p.sidewalk_width + 0.3)


def _blocks(terrain: Terrain, roads: RoadNetwork, p: CityParams, style_rng: np.random.Generator,
            rng: np.random.Generator, lots: list[Lot]) -> list[CityObject]:
    """Buildings, parks and squares, one use per block (recorded in ``lots``); layouts repeat
    across lots of equal size."""
    styles = [random_style(style_rng, p.relief_probability, p.balcony_probability)
              for _ in range(p.facade_styles)]
    lp = LayoutParams(floors=p.floors, tower_floors=p.tower_floors,
                      wall_probability=p.wall_probability)
    templates: dict[tuple[float, float], LotLayout] = {}
    out: list[CityObject] = []
    rects = _lots(roads, p)
    uses = _lot_uses(len(rects), p, rng)
    for k, (x0, y0, x1, y1) in enumerate(rects):
        W, H = x1 - x0, y1 - y0
        centre = ((x0 + x1) / 2, (y0 + y1) / 2)
        kind = uses[k]
        if W < 8 or H < 8:
            continue
        if kind == "square":
            out += _square(f"square{k}", centre, W, H, terrain, rng)
        elif kind == "park":
            out += _park(f"park{k}", centre, W, H, terrain, roads, p, rng)
        else:
            layout = _pick_layout(templates, W, H, styles, lp, p, rng)
            out += _place_layout(f"block{k}", layout, centre, terrain, roads, p)
        lots.append(Lot(k, kind, x0, y0, x1, y1))
    return out


def _lot_uses(n: int, p: CityParams, rng: np.random.Generator) -> list[str]:
    """Use of every lot: at least one square and one park once there are four lots."""
    n_sq = round(p.square_fraction * n)
    n_pk = round(p.park_fraction * n)
    if n >= 4:
        n_sq = max(n_sq, int(p.square_fraction > 0))
        n_pk = max(n_pk, int(p.park_fraction > 0))
    uses = ["square"] * n_sq + ["park"] * n_pk
    uses += ["buildings"] * (n - len(uses))
    return [uses[i] for i in rng.permutation(n)]


def _pick_layout(templates: dict, W: float, H: float, styles: list, lp: LayoutParams,
                 p: CityParams, rng: np.random.Generator) -> LotLayout:
    """Reuse an earlier layout of a lot of the same size (rotated 0/180, or 90/270 if
    transposed) with probability ``repeat_fraction``; otherwise make and remember a new one."""
    key, tkey = (round(W, 2), round(H, 2)), (round(H, 2), round(W, 2))
    reuse = rng.random() < p.repeat_fraction
    half_turn = 2 * int(rng.integers(2))
    if reuse and key in templates:
        return templates[key].placed(half_turn, 0.0, 0.0)
    if reuse and tkey in templates:
        return templates[tkey].placed(half_turn + 1, 0.0, 0.0)
    layout = random_layout(W, H, styles, lp, rng)
    templates.setdefault(key, layout)
    return layout


def _place_layout(name: str, layout: LotLayout, centre: tuple[float, float], terrain: Terrain,
                  roads: RoadNetwork, p: CityParams) -> list[CityObject]:
    placed = layout.placed(0, *centre)
    out: list[CityObject] = []
    for i, b in enumerate(placed.buildings):
        outline = b.boundary()
        if not _clear_of_roads(roads, outline, p):
            continue  # a curved road runs through this lot
        base = ob.ground_under(terrain, outline)
        wall_parts, glass_parts = building_parts(b, base)
        attrs = {"kind": "building", "footprint": b.kind, "floors": b.floors}
        out.append(CityObject(f"{name}_b{i}", Semantic.BUILDING, b.style.reflectivity,
                              merge(wall_parts), True, False, attrs))
        if glass_parts:
            out.append(CityObject(f"{name}_b{i}_glass", Semantic.BUILDING,
                                  b.style.glass_reflectivity, merge(glass_parts), True, False,
                                  {**attrs, "kind": "glass"}))
    for i, s in enumerate(placed.segments):
        pts = np.linspace(s.p0, s.p1, 8)
        if not _clear_of_roads(roads, pts, p):
            continue
        make = ob.wall if s.kind == "wall" else ob.fence
        out.append(make(f"{name}_{s.kind}{i}", s.p0, s.p1, terrain))
    return out


def _square(name: str, centre: tuple[float, float], W: float, H: float, terrain: Terrain,
            rng: np.random.Generator) -> list[CityObject]:
    """Open square: a monument, a few benches and bollards; otherwise empty ground."""
    c = np.asarray(centre)
    out = [ob.monument(f"{name}_monument", c, terrain, rng)]
    for k in range(int(rng.integers(2, 5))):
        xy = c + rng.uniform(-0.35, 0.35, 2) * (W, H)
        out.append(ob.bench(f"{name}_bench{k}", xy, float(rng.uniform(0, np.pi)), terrain))
    for k, (sx, sy) in enumerate(_CORNERS):
        xy = c + np.array([sx * (W / 2 - 1), sy * (H / 2 - 1)])
        out.append(ob.bollard(f"{name}_bollard{k}", xy, terrain))
    return out


def _scatter(n: int, centre: F64, W: float, H: float, min_dist: float,
             rng: np.random.Generator) -> F64:
    """Up to ``n`` points in the rectangle, at least ``min_dist`` apart (dart throwing)."""
    pts: list[F64] = []
    for _ in range(20 * n):
        if len(pts) >= n:
            break
        q = centre + rng.uniform(-0.5, 0.5, 2) * (W, H)
        if all(np.linalg.norm(q - r) >= min_dist for r in pts):
            pts.append(q)
    return np.array(pts).reshape(-1, 2)


def _park(name: str, centre: tuple[float, float], W: float, H: float, terrain: Terrain,
          roads: RoadNetwork, p: CityParams, rng: np.random.Generator) -> list[CityObject]:
    """Park: scattered trees and shrubs, a fence or hedge around with an opening."""
    c = np.asarray(centre, dtype=np.float64)
    out: list[CityObject] = []
    trees = _scatter(int(p.park_tree_density * W * H), c, W - 6, H - 6, 6.0, rng)
    for k, xy in enumerate(trees):
        if roads.clearance(xy[None])[0] > p.sidewalk_width + 2:
            out += ob.tree(f"{name}_tree{k}", random_tree_attrs(xy, rng), terrain)
    shrubs = _scatter(int(p.shrub_density * W * H), c, W - 3, H - 3, 2.5, rng)
    for k, xy in enumerate(shrubs):
        if roads.clearance(xy[None])[0] > p.sidewalk_width + 1:
            out.append(ob.shrub(f"{name}_shrub{k}", random_shrub_attrs(xy, rng), terrain))
    corners = [c + np.array([sx * W / 2, sy * H / 2]) for sx, sy in _CORNERS]
    first_fence = int(rng.integers(2))  # fences on two opposite sides, hedges on the others
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        if not _clear_of_roads(roads, np.linspace(a, b, 8), p):
            continue
        if k == 0:  # entrance in the middle of the first side
            mid, d = (a + b) / 2, (b - a) / np.linalg.norm(b - a)
            runs = [(a, mid - 2.0 * d), (mid + 2.0 * d, b)]
        else:
            runs = [(a, b)]
        for r, (u, v) in enumerate(runs):
            out.append(ob.fence(f"{name}_fence{k}{r}", u, v, terrain) if k % 2 == first_fence
                       else ob.hedge(f"{name}_hedge{k}{r}", u, v, terrain))
    return out


def random_tree_attrs(xy: F64, rng: np.random.Generator) -> dict:
    r = float(rng.uniform(1.8, 3.5))
    return {"xy": [float(xy[0]), float(xy[1])], "trunk_height": float(rng.uniform(2.0, 3.8)),
            "trunk_radius": float(rng.uniform(0.12, 0.25)),
            "crown_radii": [r, r * float(rng.uniform(0.85, 1.15)), float(rng.uniform(2.0, 4.0))],
            "leaves": True, "deciduous": bool(rng.random() < 0.75),
            "reflectivity": float(rng.uniform(0.25, 0.45)),
            "branch_yaw": float(rng.uniform(0, np.pi))}


def random_shrub_attrs(xy: F64, rng: np.random.Generator) -> dict:
    r = float(rng.uniform(0.5, 1.3))
    return {"xy": [float(xy[0]), float(xy[1])], "radii": [r, r * float(rng.uniform(0.7, 1.3)),
                                                          r * float(rng.uniform(0.5, 0.9))],
            "reflectivity": float(rng.uniform(0.25, 0.4))}


# ----------------------------------------------------------------------------- along the roads


def along(edge: RoadEdge, s_m: F64) -> tuple[F64, F64]:
    """Points (M, 2) and unit tangents (M, 2) at arc lengths ``s_m`` along an edge."""
    p = edge.centerline_p2
    seg = np.diff(p, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = np.clip(np.asarray(s_m, dtype=np.float64), 0.0, cum[-1])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - cum[k]) / np.maximum(seg_len[k], 1e-12)
    tangent = seg[k] / np.maximum(seg_len[k], 1e-12)[:, None]
    return p[k] + frac[:, None] * seg[k], tangent


def _side_stations(edge: RoadEdge, spacing: float, offset: float, side: float,
                   start: float) -> tuple[F64, F64]:
    """Points at lateral ``offset`` on one side, every ``spacing`` m from ``start``."""
    s = np.arange(start, edge.length, spacing)
    pts, tan = along(edge, s)
    normal = np.column_stack([-tan[:, 1], tan[:, 0]])
    return pts + side * offset * normal, tan


def _street_trees(terrain: Terrain, roads: RoadNetwork, p: CityParams,
                  rng: np.random.Generator) -> list[CityObject]:
    out: list[CityObject] = []
    if p.tree_spacing <= 0:
        return out
    for e, edge in enumerate(roads.edges):
        for side in (1.0, -1.0):
            pts, _ = _side_stations(edge, p.tree_spacing, edge.width / 2 + 1.0, side,
                                    float(rng.uniform(0, p.tree_spacing)))
            keep = (rng.random(len(pts)) < p.tree_probability)
            keep &= roads.clearance(pts, exclude_edge=e) > 2.0
            for k in np.flatnonzero(keep):
                out += ob.tree(f"tree_{e}_{int(side > 0)}_{k}", random_tree_attrs(pts[k], rng),
                               terrain)
    return out


def _poles_and_signs(terrain: Terrain, roads: RoadNetwork, p: CityParams,
                     rng: np.random.Generator) -> list[CityObject]:
    """Street lights on alternating sides; a sign near each end of some roads."""
    out: list[CityObject] = []
    for e, edge in enumerate(roads.edges):
        if p.pole_spacing > 0:
            for side in (1.0, -1.0):
                start = p.pole_spacing / 2 if side > 0 else p.pole_spacing
                pts, tan = _side_stations(edge, 2 * p.pole_spacing, edge.width / 2 + 0.4, side,
                                          start)
                ok = roads.clearance(pts, exclude_edge=e) > 1.0
                for k in np.flatnonzero(ok):
                    yaw = float(np.arctan2(-side * tan[k, 0], side * tan[k, 1]))  # arm over road
                    out.append(ob.street_light(f"light_{e}_{int(side > 0)}_{k}", pts[k], yaw,
                                               terrain))
        for end, side in ((0, -1.0), (1, 1.0)):
            if rng.random() >= p.sign_probability:
                continue
            s = 9.0 if end == 0 else edge.length - 9.0
            pts, tan = along(edge, np.array([s]))
            normal = np.array([-tan[0, 1], tan[0, 0]])
            xy = pts[0] + side * (edge.width / 2 + 0.5) * normal
            if roads.clearance(xy[None], exclude_edge=e)[0] > 1.0:
                facing = float(np.arctan2(*(tan[0] * (-1 if end else 1))[::-1]))
                out += ob.sign(f"sign_{e}_{end}", xy, facing, terrain)
    return out


def _parked_cars(terrain: Terrain, roads: RoadNetwork, p: CityParams,
                 rng: np.random.Generator) -> list[CityObject]:
    """Cars in 6.5 m slots along both curbs, away from junctions."""
    out: list[CityObject] = []
    for e, edge in enumerate(roads.edges):
        for side in (1.0, -1.0):
            pts, tan = _side_stations(edge, 6.5, edge.width / 2 - 1.15, side, 4.0)
            keep = rng.random(len(pts)) < p.car_density
            keep &= roads.clearance(pts, exclude_edge=e) > 4.0
            for k in np.flatnonzero(keep):
                yaw = float(np.arctan2(tan[k, 1], tan[k, 0])) + (np.pi if side > 0 else 0.0)
                jitter = pts[k] + tan[k] * rng.uniform(-0.4, 0.4)
                attrs = {**ob.random_car_attrs(jitter, yaw, rng), "edge": e, "side": side}
                out.append(ob.car(f"car_{e}_{int(side > 0)}_{k}", attrs, terrain))
    return out
