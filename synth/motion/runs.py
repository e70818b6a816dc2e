"""The design of a dataset's train and test runs on the road graph.

Like NCLT and Oxford (paper, Sec. 4 and supplementary "Dataset Selection"), train and test runs
cover the same streets but are not copies of each other:

* every training run drives all training roads (a covering tour, its own random order);
* test runs differ from the training runs: some drive a training run's route backwards
  (opposite headings at the same places), all take another line across the road (a lateral
  shift and a slow wander), segway runs turn around at some junctions (yaw variety);
* some test runs also take "detours": roads that no training run uses, far enough from every
  training road that their frames lie 10-19 m and more from the nearest training pose, like the
  non-overlapping parts of NCLT 2012-05-26.

:func:`distance_to_training` measures the last point, for tests and reports.
"""

from __future__ import annotations

import datetime as dt
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from leader.errors import ConfigError, GeometryError
from synth.motion.platform import PlatformParams, platform_preset
from synth.motion.routes import (
    LaneSpec,
    Network,
    Path2D,
    PathParams,
    RoadGraph,
    Route,
    concat_routes,
    covering_tour,
    offset_path,
    path_along_edge,
    route_to_path,
    split_route,
    truncate_route,
    wander_offsets,
)
from synth.world.roads import component_count

F64 = NDArray[np.float64]

DISTANCE_BINS_M = (0.0, 1.0, 2.0, 5.0, 10.0, 19.0, np.inf)


@dataclass(frozen=True)
class RunPlanParams:
    """What to plan. Names are the caller's (e.g. NCLT-like dates "2012-01-22")."""

    train_names: tuple[str, ...]
    test_names: tuple[str, ...]
    platform: str = "segway"
    lane_mode: str | None = None  # None: the platform's default ("center" / "right")
    train_coverage: str = "each"  # "each" run covers all roads | "split" one tour among them
    max_length_m: float | None = None  # per run
    reverse_fraction: float = 0.5  # share of test runs that drive a training route backwards
    train_shift_m: float | None = None  # std of a training run's lateral shift (None: platform)
    test_shift_m: float | None = None  # size of a test run's lateral shift, random sign
    train_wander_m: float = 0.15
    test_wander_m: float = 0.6
    wander_wavelength_m: float = 60.0
    n_detour_edges: int = 2
    detour_gap_m: tuple[float, float] = (12.0, 22.0)  # preferred farthest distance of a detour
    detour_runs: tuple[str, ...] | None = None  # None: the last test run
    uturns_per_test_run: int = 2  # only for platforms that can turn on the spot
    start_times_us: tuple[int, ...] | None = None  # train then test; None: from the names
    season_indices: tuple[int, ...] | None = None  # train then test; None: from the month
    ds_m: float = 0.1

    def __post_init__(self) -> None:
        if not self.train_names or not self.test_names:
            raise ConfigError("RunPlanParams: expected at least one train and one test name")
        names = self.train_names + self.test_names
        if len(set(names)) != len(names):
            raise ConfigError(f"RunPlanParams: run names must be unique, got {names}")
        if self.train_coverage not in ("each", "split"):
            raise ConfigError(f"RunPlanParams.train_coverage: expected 'each' or 'split', got "
                              f"{self.train_coverage!r}")
        for attr in ("start_times_us", "season_indices"):
            val = getattr(self, attr)
            if val is not None and len(val) != len(names):
                raise ConfigError(f"RunPlanParams.{attr}: expected {len(names)} values, got "
                                  f"{len(val)}")


@dataclass(frozen=True, eq=False)
class RunPlan:
    """One sequence: its route on the road graph and the path the platform will track."""

    name: str
    split: str  # "train" | "test"
    platform: str
    route: Route
    direction: int  # +1: as planned; -1: a training run's route driven backwards
    lane: LaneSpec  # lane mode and this run's lateral shift (extra_m)
    wander_amplitude_m: float
    start_time_us: int
    season_index: int
    seed: int  # for driving it (speed profile, vibration)
    path: Path2D = field(repr=False)
    detour_edges: tuple[int, ...] = ()
    uturns: int = 0


# ----------------------------------------------------------------------------- names
def start_time_from_name(name: str, fallback_us: int) -> int:
    """UTC microseconds of a date in the name ("2012-01-22", "2019-01-11-14-02-26-...")."""
    m = re.match(r"(\d{4})-(\d{2})-(\d{2})(?:-(\d{2})-(\d{2})-(\d{2}))?", name)
    if not m:
        return fallback_us
    y, mo, d = (int(v) for v in m.groups()[:3])
    h, mi, s = (int(v) for v in m.groups()[3:]) if m.group(4) else (12, 0, 0)
    stamp = dt.datetime(y, mo, d, h, mi, s, tzinfo=dt.timezone.utc)
    return int(stamp.timestamp()) * 1_000_000


def season_from_name(name: str, fallback: int) -> int:
    """0 winter (Dec-Feb), 1 spring, 2 summer, 3 autumn, from the month in the name."""
    m = re.match(r"\d{4}-(\d{2})", name)
    return (int(m.group(1)) % 12) // 3 if m else fallback


# ----------------------------------------------------------------------------- detours
def _connected(n_nodes: int, net: Network, edges: set[int], nodes: set[int]) -> bool:
    """Whether ``nodes`` are connected using ``edges`` only."""
    pairs = ((net.edges[e].a, net.edges[e].b) for e in edges)
    return component_count(n_nodes, pairs, nodes) <= 1


def edge_samples(net: Network, edges: Sequence[int], spacing_m: float = 1.0) -> tuple[F64, F64]:
    """Points every ``spacing_m`` along the centrelines of ``edges`` and their edge ids."""
    pts, ids = [], []
    for e in edges:
        line = np.asarray(net.edges[e].centerline_p2, dtype=np.float64)
        seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
        s = np.r_[0.0, np.cumsum(seg)]
        q = np.linspace(0.0, s[-1], max(int(np.ceil(s[-1] / spacing_m)), 1) + 1)
        pts.append(np.stack([np.interp(q, s, line[:, 0]), np.interp(q, s, line[:, 1])], 1))
        ids.append(np.full(len(q), e))
    return np.concatenate(pts), np.concatenate(ids)


def detour_gap(net: Network, edge: int, others: Sequence[int]) -> float:
    """Largest distance from a point of ``edge`` to the centrelines of ``others``."""
    xy, _ = edge_samples(net, [edge])
    ref, _ = edge_samples(net, others)
    return float(cKDTree(ref).query(xy)[0].max())


class _GapIndex:
    """Samples of every edge in one KD-tree, for the gap of many candidate detours."""

    def __init__(self, net: Network, edges: Sequence[int], spacing_m: float = 1.0) -> None:
        self.xy, self.ids = edge_samples(net, edges, spacing_m)
        self.tree = cKDTree(self.xy)
        self.count = np.bincount(self.ids, minlength=len(net.edges))

    def gap(self, edge: int, excluded: set[int]) -> float:
        """Largest distance from ``edge`` to the samples of edges not in ``excluded``."""
        own = self.xy[self.ids == edge]
        k = min(int(sum(self.count[e] for e in excluded)) + 8, len(self.xy))
        dist, idx = self.tree.query(own, k=k)
        dist, idx = dist.reshape(len(own), -1), idx.reshape(len(own), -1)
        mask = np.isin(self.ids[np.minimum(idx, len(self.ids) - 1)], list(excluded)) | \
            ~np.isfinite(dist)
        best = np.where(mask, np.inf, dist).min(axis=1)
        return float(best.max())


def choose_detour_edges(net: Network, n: int, gap_m: tuple[float, float],
                        rng: np.random.Generator, allowed: set[int] | None = None,
                        min_degree: int = 1) -> tuple[int, ...]:
    """Up to ``n`` edges to keep out of training: their removal leaves the rest connected,
    every junction with at least ``min_degree`` roads (2: no new dead ends, for platforms that
    cannot turn round), and their farthest point lies ``gap_m[0]``..``gap_m[1]`` from the
    remaining roads (edges with a larger gap fill up when too few fit)."""
    pool = set(range(len(net.edges))) if allowed is None else set(allowed)
    nodes = {v for e in pool for v in (net.edges[e].a, net.edges[e].b)}
    index = _GapIndex(net, sorted(pool))
    chosen: list[int] = []
    spare: list[tuple[float, int]] = []
    for e in (int(x) for x in rng.permutation(sorted(pool))):
        if len(chosen) == n:
            break
        rest = pool - set(chosen) - {e}
        if not _keeps_network(net, rest, nodes, min_degree):
            continue
        gap = index.gap(e, {*chosen, e})
        if gap_m[0] <= gap <= gap_m[1]:
            chosen.append(e)
        elif gap > gap_m[1]:
            spare.append((gap, e))
    for _, e in sorted(spare):
        rest = pool - set(chosen) - {e}
        if len(chosen) < n and _keeps_network(net, rest, nodes, min_degree):
            chosen.append(e)
    return tuple(chosen)


def _keeps_network(net: Network, edges: set[int], nodes: set[int], min_degree: int) -> bool:
    degree = np.bincount([v for e in edges for v in (net.edges[e].a, net.edges[e].b)],
                         minlength=len(net.nodes_k2))
    return bool(degree[list(nodes)].min() >= min_degree) and \
        _connected(len(net.nodes_k2), net, edges, nodes)


def _without_dead_ends(net: Network, edges: set[int]) -> set[int]:
    """Drop edges leading into dead ends (repeatedly), for platforms that cannot turn round."""
    edges = set(edges)
    while True:
        degree: dict[int, int] = {}
        for e in edges:
            for v in (net.edges[e].a, net.edges[e].b):
                degree[v] = degree.get(v, 0) + 1
        dead = {e for e in edges if min(degree[net.edges[e].a], degree[net.edges[e].b]) < 2}
        if not dead or dead == edges:
            return edges
        edges -= dead


# ----------------------------------------------------------------------------- routes
def _detour_route(net: Network, detours: tuple[int, ...], allowed: set[int],
                  rng: np.random.Generator, max_turn_deg: float) -> Route:
    """Drive each detour edge first (each in the direction reached first), then cover the
    training roads."""
    graph = RoadGraph(net, allowed | set(detours), max_turn_deg)
    first = net.edges[detours[0]]
    walk = [Route((int(rng.choice([first.a, first.b])),), ())]
    for e in detours:
        walk.append(path_along_edge(graph, walk[-1].nodes[-1], e,
                                    graph.last_directed(walk[-1])))
    walk = [concat_routes(walk)]
    rest = covering_tour(net, rng, allowed=allowed | set(detours), edges=allowed,
                         start=walk[0].nodes[-1], max_turn_deg=max_turn_deg,
                         incoming=graph.last_directed(walk[0]))
    return concat_routes([*walk, rest])


def _insert_uturns(net: Network, route: Route, n: int, rng: np.random.Generator) -> Route:
    """Turn round ``n`` times: at random nodes of the walk, drive the next edge, come back,
    drive it again (the platform passes the same places with the opposite heading)."""
    if n <= 0 or len(route.edges) < 2:
        return route
    at = sorted(int(k) for k in rng.choice(len(route.edges), size=min(n, len(route.edges)),
                                           replace=False))
    nodes, edges = [route.nodes[0]], []
    for k, e in enumerate(route.edges):
        u, v = route.nodes[k], route.nodes[k + 1]
        if k in at:
            nodes += [v, u]
            edges += [e, e]
        nodes.append(v)
        edges.append(e)
    return Route(tuple(nodes), tuple(edges))


def _limit(net: Network, route: Route, max_length_m: float | None) -> Route:
    return route if max_length_m is None else truncate_route(net, route, max_length_m)


# ----------------------------------------------------------------------------- planning
def plan_runs(city: object | None, roads: Network, terrain: object | None,
              params: RunPlanParams, seed: int) -> list[RunPlan]:
    """Named train and test runs (train first), see the module docstring.

    ``city`` and ``terrain`` are accepted for the generator's call convention and not needed
    for planning (the terrain comes in when driving).
    """
    del city, terrain
    rng = np.random.default_rng(seed)
    plat = platform_preset(params.platform)
    can_turn = plat.max_turn_deg >= 180.0
    roads_ok = set(range(len(roads.edges)))
    if not can_turn:
        roads_ok = _without_dead_ends(roads, roads_ok)
    detours = choose_detour_edges(roads, params.n_detour_edges, params.detour_gap_m, rng,
                                  roads_ok, min_degree=1 if can_turn else 2)
    allowed = roads_ok - set(detours)
    train_routes = _train_routes(roads, params, allowed, rng, plat.max_turn_deg)
    plans = [_plan(roads, params, plat, k, n, "train", r, +1, rng, detours)
             for k, (n, r) in enumerate(zip(params.train_names, train_routes, strict=True))]
    detour_runs = params.detour_runs if params.detour_runs is not None else params.test_names[-1:]
    n_rev = round(params.reverse_fraction * len(params.test_names))
    for j, name in enumerate(params.test_names):
        k = len(params.train_names) + j
        if name in detour_runs and detours:
            route, direction = _detour_route(roads, detours, allowed, rng, plat.max_turn_deg), +1
        elif j < n_rev:
            route, direction = train_routes[j % len(train_routes)].reversed(), -1
        else:
            route = covering_tour(roads, rng, allowed=allowed, max_turn_deg=plat.max_turn_deg)
            direction = +1
        if can_turn:
            route = _insert_uturns(roads, route, params.uturns_per_test_run, rng)
        route = _limit(roads, route, params.max_length_m)
        plans.append(_plan(roads, params, plat, k, name, "test", route, direction, rng,
                           detours))
    return plans


def _train_routes(net: Network, params: RunPlanParams, allowed: set[int],
                  rng: np.random.Generator, max_turn_deg: float) -> list[Route]:
    n = len(params.train_names)
    if params.train_coverage == "split":
        tour = covering_tour(net, rng, allowed=allowed, max_turn_deg=max_turn_deg)
        return split_route(tour, n, net)
    return [_limit(net, covering_tour(net, rng, allowed=allowed, max_turn_deg=max_turn_deg),
                   params.max_length_m) for _ in range(n)]


def _plan(net: Network, params: RunPlanParams, plat: PlatformParams, k: int, name: str,
          split: str, route: Route, direction: int, rng: np.random.Generator,
          detour_set: tuple[int, ...]) -> RunPlan:
    """Lane, shift and wander of one run, and its path."""
    test = split == "test"
    train_std, test_size = plat.lateral_shift_m
    if test:
        size = test_size if params.test_shift_m is None else params.test_shift_m
        shift = size * float(rng.choice([-1.0, 1.0]))
    else:
        std = train_std if params.train_shift_m is None else params.train_shift_m
        shift = float(np.clip(rng.normal(0.0, std), -2 * std, 2 * std))
    lane = LaneSpec(params.lane_mode or plat.lane_mode, extra_m=shift)
    pp = PathParams(lane, plat.corner_radius_m, plat.uturn_radius_m, params.ds_m,
                    min_corner_radius_m=plat.min_turn_radius_m)
    path = route_to_path(net, route, pp)
    amp = params.test_wander_m if test else params.train_wander_m
    if amp > 0:
        wander = wander_offsets(path.s_m, amp, params.wander_wavelength_m, rng,
                                curvature_m=path.curvature_m)
        path = offset_path(path, wander, params.ds_m)
    base_us = start_time_from_name("2012-01-01", 0) + k * 86_400_000_000
    start = (params.start_times_us[k] if params.start_times_us is not None
             else start_time_from_name(name, base_us))
    season = (params.season_indices[k] if params.season_indices is not None
              else season_from_name(name, k % 4))
    used = tuple(sorted(set(route.edges) & set(detour_set)))
    return RunPlan(name, split, params.platform, route, direction, lane, amp, start, season,
                   int(rng.integers(2**31)), path, used, route.uturns())


# ----------------------------------------------------------------------------- distances
def distance_to_training(test_xy: ArrayLike, train_xy: ArrayLike) -> F64:
    """Distance from every test position (N, 2|3) to the nearest training position (M, 2|3),
    in the plane (x, y)."""
    test = np.asarray(test_xy, dtype=np.float64)
    train = np.asarray(train_xy, dtype=np.float64)
    if test.ndim != 2 or train.ndim != 2 or test.shape[1] < 2 or train.shape[1] < 2:
        raise GeometryError(f"distance_to_training: expected (N, 2|3) and (M, 2|3) positions, "
                            f"got {test.shape} and {train.shape}")
    if len(train) == 0:
        raise GeometryError("distance_to_training: no training position")
    return cKDTree(train[:, :2]).query(test[:, :2])[0]


def distance_histogram(dist_m: ArrayLike,
                       bins_m: Sequence[float] = DISTANCE_BINS_M) -> dict[str, float]:
    """Share of frames per distance band ("0-1", ..., "10-19", "19-inf") plus percentiles."""
    d = np.asarray(dist_m, dtype=np.float64)
    counts, _ = np.histogram(d, bins=np.asarray(bins_m, dtype=np.float64))
    out = {f"{lo:g}-{hi:g}": float(c) / max(len(d), 1)
           for lo, hi, c in zip(bins_m[:-1], bins_m[1:], counts, strict=True)}
    for q in (50, 90, 99, 100):
        out[f"p{q}"] = float(np.percentile(d, q)) if len(d) else float("nan")
    return out


def plan_distances(plans: Sequence[RunPlan], spacing_m: float = 0.5) -> dict[str, F64]:
    """Distance of every test path sample (every ``spacing_m``) to the training paths."""
    def samples(path: Path2D) -> F64:
        return path.position(np.arange(0.0, path.length, spacing_m))

    train = np.concatenate([samples(p.path) for p in plans if p.split == "train"])
    return {p.name: distance_to_training(samples(p.path), train)
            for p in plans if p.split == "test"}
