"""Seasonal variants of one city: what changes between the traversals of a real dataset.

``make_season(city, season, seed)`` returns the city as seen at a later visit:

- parked cars: some removed, some shifted along the curb, some new ones parked;
- vegetation: every crown rescaled (growth, pruning); in the winter phase deciduous trees lose
  their leaves (bare branches instead of a crown), a few shrubs are removed, new ones planted;
- from season ``CONSTRUCTION_SEASON`` on, a construction site (site fence, containers and a
  tower crane) occupies half of a square (its benches are cleared; the monument stays); a city
  without squares gets it in a park, whose trees, shrubs and fences on the site are cleared.

Everything static (ground, roads, sidewalks, buildings, walls, poles, signs, trunks) is kept
as the very same objects, so its meshes are identical in every season (the one exception:
trees cleared for a construction site in a park). Season 0 is the city
itself. The result is deterministic in (city, season, seed); the construction site depends on
the city alone, so it is the same in every season that has it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from synth.world import objects as ob
from synth.world.city import City, Lot, along, random_shrub_attrs
from synth.world.scene import CityObject, Semantic

CONSTRUCTION_SEASON = 2
PHASES = ("summer", "autumn", "winter", "spring")
CROWN_SCALE = {"summer": 1.0, "autumn": 0.9, "winter": 0.85, "spring": 0.8}


@dataclass(frozen=True)
class SeasonParams:
    """Rates of change relative to season 0."""

    car_remove: float = 0.3
    car_shift: float = 0.3
    car_shift_m: tuple[float, float] = (0.8, 3.0)
    car_add: float = 0.25  # new cars as a fraction of the original count
    crown_jitter: float = 0.1  # per tree and season, relative
    shrub_remove: float = 0.1
    shrub_add: float = 0.2  # new shrubs as a fraction of the original count (at least 5)
    construction_season: int = CONSTRUCTION_SEASON


def phase(season: int) -> str:
    return PHASES[season % len(PHASES)]


def make_season(city: City, season: int, seed: int, params: SeasonParams | None = None) -> City:
    """The city at visit ``season`` (0 = the city itself); see the module docstring."""
    if season == 0:
        return city
    p = params or SeasonParams()
    rng = np.random.default_rng([seed, season, 0x5EA5])
    objs: list[CityObject] = []
    cars, crowns, shrubs = [], [], []
    for o in city.objects:
        kind = o.attrs.get("kind")
        if o.semantic == Semantic.CAR:
            cars.append(o)
        elif kind == "tree":
            crowns.append(o)
        elif kind == "shrub":
            shrubs.append(o)
        else:
            objs.append(o)
    objs += _cars(city, cars, season, p, rng)
    objs += _trees(city, crowns, season, p, rng)
    objs += _shrubs(city, shrubs, season, p, rng)
    if season >= p.construction_season:
        objs = _construction(city, objs)
    out = replace(city, objects=objs, season=season)
    out.update_bounds()
    return out


# ----------------------------------------------------------------------------- cars


def _cars(city: City, cars: list[CityObject], season: int, p: SeasonParams,
          rng: np.random.Generator) -> list[CityObject]:
    kept: list[CityObject] = []
    for o in cars:
        u = rng.random()
        if u < p.car_remove:
            continue
        if u < p.car_remove + p.car_shift:
            yaw = o.attrs["yaw"]
            step = rng.choice([-1.0, 1.0]) * rng.uniform(*p.car_shift_m)
            xy = np.asarray(o.attrs["xy"]) + step * np.array([np.cos(yaw), np.sin(yaw)])
            if city.roads.clearance(xy[None], exclude_edge=o.attrs.get("edge"))[0] > 4.0:
                attrs = {**o.attrs, "xy": [float(v) for v in xy]}
                kept.append(ob.car(f"{o.name}_s{season}", attrs, city.terrain))
                continue
        kept.append(o)
    return kept + _new_cars(city, kept, round(p.car_add * len(cars)), season, rng)


def _new_cars(city: City, present: list[CityObject], n: int, season: int,
              rng: np.random.Generator) -> list[CityObject]:
    """Up to ``n`` cars parked in free curb slots of random roads."""
    taken_t2 = np.array([o.attrs["xy"] for o in present], dtype=np.float64).reshape(-1, 2)
    out: list[CityObject] = []
    edges = city.roads.edges
    for k in range(20 * n):
        if len(out) >= n:
            break
        e = int(rng.integers(len(edges)))
        edge, side = edges[e], rng.choice([-1.0, 1.0])
        pts, tan = along(edge, np.array([rng.uniform(4.0, max(edge.length - 4.0, 4.0))]))
        normal = np.array([-tan[0, 1], tan[0, 0]])
        xy = pts[0] + side * (edge.width / 2 - 1.15) * normal
        if city.roads.clearance(xy[None], exclude_edge=e)[0] <= 4.0:
            continue
        if len(taken_t2) and np.min(np.sum((taken_t2 - xy) ** 2, axis=1)) < 36.0:
            continue  # 6 m from every parked car (vectorised: thousands in the paper city)
        yaw = float(np.arctan2(tan[0, 1], tan[0, 0])) + (np.pi if side > 0 else 0.0)
        attrs = {**ob.random_car_attrs(xy, yaw, rng), "edge": e, "side": float(side)}
        out.append(ob.car(f"car_new_s{season}_{k}", attrs, city.terrain))
        taken_t2 = np.vstack([taken_t2, xy])
    return out


# ----------------------------------------------------------------------------- vegetation


def _trees(city: City, crowns: list[CityObject], season: int, p: SeasonParams,
           rng: np.random.Generator) -> list[CityObject]:
    """Crowns rescaled per season; deciduous trees are bare in winter (trunks are kept)."""
    ph = phase(season)
    out: list[CityObject] = []
    for o in crowns:
        a = o.attrs
        scale = CROWN_SCALE[ph] * (1.0 + rng.uniform(-p.crown_jitter, p.crown_jitter))
        attrs = {**a, "crown_radii": [r * scale for r in a["crown_radii"]],
                 "leaves": not (ph == "winter" and a.get("deciduous", True))}
        name = o.name.removesuffix("_crown")
        crown = ob.tree(name, attrs, city.terrain)[1]  # [trunk, crown]: the trunk is static
        out.append(replace(crown, name=f"{crown.name}_s{season}"))
    return out


def _shrubs(city: City, shrubs: list[CityObject], season: int, p: SeasonParams,
            rng: np.random.Generator) -> list[CityObject]:
    kept = [o for o in shrubs if rng.random() >= p.shrub_remove]
    n_new = max(round(p.shrub_add * len(shrubs)), 5)
    anchors = [o.attrs["xy"] for o in city.objects if o.attrs.get("kind") in ("tree", "shrub")]
    new: list[CityObject] = []
    for k in range(10 * n_new):
        if len(new) >= n_new or not anchors:
            break
        base = np.asarray(anchors[int(rng.integers(len(anchors)))], dtype=np.float64)
        ang, dist = rng.uniform(0, 2 * np.pi), rng.uniform(1.5, 3.5)
        xy = base + dist * np.array([np.cos(ang), np.sin(ang)])
        if city.roads.clearance(xy[None])[0] > city.params.sidewalk_width + 0.5:
            new.append(ob.shrub(f"shrub_new_s{season}_{k}", random_shrub_attrs(xy, rng),
                                city.terrain))
    return kept + new


# ----------------------------------------------------------------------------- construction


def construction_lot(city: City) -> Lot | None:
    """The square (else park) that becomes a construction site: chosen from the city seed."""
    rng = np.random.default_rng([city.seed, 0xC0457])
    for kind in ("square", "park"):
        lots = [lot for lot in city.lots if lot.kind == kind and min(lot.size) > 24.0]
        if lots:
            return lots[int(rng.integers(len(lots)))]
    return None


def _site_rect(lot: Lot) -> tuple[float, float, float, float]:
    """The half of the lot away from its centre (squares keep their central monument)."""
    (cx, cy), (W, H) = lot.centre, lot.size
    return (cx + 3.0, cy - H / 2 + 2.0, cx + W / 2 - 2.0, cy + H / 2 - 2.0)


def _inside(xy: object, rect: tuple[float, float, float, float], margin: float = 1.0) -> bool:
    if xy is None:
        return False
    x, y = np.asarray(xy, dtype=np.float64)[:2]
    return rect[0] - margin <= x <= rect[2] + margin and rect[1] - margin <= y <= rect[3] + margin


def _construction(city: City, objs: list[CityObject]) -> list[CityObject]:
    """Clear the site's movable clutter and vegetation, then fence it and fill it."""
    lot = construction_lot(city)
    if lot is None:
        return objs
    rect = _site_rect(lot)
    clear = {"tree", "trunk", "shrub", "hedge", "bench", "fence"}
    kept = []
    for o in objs:
        xy = o.attrs.get("xy", o.attrs.get("p0"))
        if o.attrs.get("kind") in clear and o.name.startswith(("park", "square")) and _inside(
                xy, rect):
            continue
        kept.append(o)
    return kept + site_objects(city, rect)


def site_objects(city: City, rect: tuple[float, float, float, float]) -> list[CityObject]:
    """Site fence with a gate, a row of (partly stacked) containers and a tower crane."""
    rng = np.random.default_rng([city.seed, 0xC0458])
    x0, y0, x1, y1 = rect
    t = city.terrain
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    out = [ob.fence(f"site_fence{k}", corners[k], corners[(k + 1) % 4], t, height=2.0,
                    static=False, post_spacing=2.0) for k in range(1, 4)]
    out.append(ob.fence("site_fence0", corners[0], ((x0 + x1) / 2 - 2.5, y0), t, height=2.0,
                        static=False, post_spacing=2.0))
    n = int(rng.integers(3, 6))
    for k in range(n):
        xy = (x0 + 4.5, y0 + 3.0 + k * 3.2)
        if xy[1] > y1 - 2.0:
            break
        out.append(ob.container(f"site_container{k}", xy, 0.0, t, stacked=1 + int(k % 3 == 1),
                                reflectivity=float(rng.uniform(0.35, 0.7))))
    crane_xy = ((x0 + x1) / 2 + 2.0, (y0 + y1) / 2)
    out.append(ob.crane("site_crane", crane_xy, float(rng.uniform(0, 2 * np.pi)), t))
    return out
