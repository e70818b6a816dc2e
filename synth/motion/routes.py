"""Route planning on the road graph, and routes turned into paths for the platform.

A :class:`Route` is a walk on the road graph (node and edge sequences). It becomes a drivable
:class:`synth.motion.paths.Path2D` in three steps (:func:`route_to_path`): the centreline polyline
of its edges, a lateral offset (drive on the right lane, the centre of a path, or a sidewalk;
U-turns become arcs), and corner blending (circular fillets at the junction corners, so the
curvature stays bounded by 1/corner_radius); the geometry of the last two lives in
:mod:`synth.motion.paths` (re-exported here). Offsets are positive to the RIGHT of the direction of
travel (right-hand traffic).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from leader.errors import ConfigError, GeometryError
from synth.motion.paths import (  # noqa: F401 (re-exported: the path half moved there)
    UTURN_DEG,
    Path2D,
    _unit,
    blend_corners,
    offset_path,
    offset_polyline,
    wander_offsets,
)

F64 = NDArray[np.float64]


class Edge(Protocol):
    a: int
    b: int
    centerline_p2: np.ndarray
    width: float
    kind: str


class Network(Protocol):
    """What planning needs from ``synth.world.roads.RoadNetwork``."""

    nodes_k2: np.ndarray
    edges: Sequence[Edge]


# ----------------------------------------------------------------------------------- routes
@dataclass(frozen=True)
class Route:
    """A walk: ``nodes[i]`` -> ``nodes[i + 1]`` along edge ``edges[i]``."""

    nodes: tuple[int, ...]
    edges: tuple[int, ...]

    def __post_init__(self) -> None:
        if len(self.nodes) != len(self.edges) + 1:
            raise GeometryError(f"Route: expected len(nodes) == len(edges) + 1, got "
                                f"{len(self.nodes)} nodes and {len(self.edges)} edges")

    def reversed(self) -> Route:
        """The same walk driven in the opposite direction."""
        return Route(self.nodes[::-1], self.edges[::-1])

    def length(self, net: Network) -> float:
        lengths = edge_lengths(net)
        return float(sum(lengths[e] for e in self.edges))

    def uturns(self) -> int:
        """Number of places where the walk turns back along the edge it came on."""
        return sum(a == b for a, b in zip(self.edges[:-1], self.edges[1:], strict=True))


def edge_lengths(net: Network) -> F64:
    """Polyline length of every edge's centreline."""
    return np.array([float(np.linalg.norm(np.diff(np.asarray(e.centerline_p2), axis=0),
                                          axis=1).sum()) for e in net.edges])


class RoadGraph:
    """Directed view of a road network for planning with turn limits.

    Directed edge ``d = 2 e`` drives edge ``e`` from ``a`` to ``b``, ``d = 2 e + 1`` from ``b``
    to ``a``. A walk may go from ``d1`` into ``d2`` when ``d2`` leaves the node ``d1`` arrives
    at and the heading changes by at most ``max_turn_deg`` there (180: U-turns allowed).
    """

    def __init__(self, net: Network, allowed: set[int] | None = None,
                 max_turn_deg: float = 180.0) -> None:
        self.net = net
        self.lengths = np.repeat(edge_lengths(net), 2)
        self.max_turn_cos = float(np.cos(np.radians(min(max_turn_deg, 180.0))))
        n_dir = 2 * len(net.edges)
        self.tail = np.empty(n_dir, dtype=np.int64)
        self.head = np.empty(n_dir, dtype=np.int64)
        self.u_out = np.empty((n_dir, 2))  # heading when leaving the tail
        self.u_in = np.empty((n_dir, 2))  # heading when arriving at the head
        self.leaving: list[list[int]] = [[] for _ in range(len(net.nodes_k2))]
        self.relaxed: RoadGraph | None = None
        for e, edge in enumerate(net.edges):
            line = np.asarray(edge.centerline_p2, dtype=np.float64)
            for d, pts, (t, h) in ((2 * e, line, (edge.a, edge.b)),
                                   (2 * e + 1, line[::-1], (edge.b, edge.a))):
                self.tail[d], self.head[d] = t, h
                self.u_out[d] = _unit(pts[1] - pts[0])
                self.u_in[d] = _unit(pts[-1] - pts[-2])
                if allowed is None or e in allowed:
                    self.leaving[t].append(d)

    def can_follow(self, d1: int | None, d2: int) -> bool:
        if d1 is None:
            return True
        if d1 // 2 == d2 // 2 and d1 != d2:  # a U-turn onto the same road
            return self.max_turn_cos <= -1.0 + 1e-12
        return float(self.u_in[d1] @ self.u_out[d2]) >= self.max_turn_cos - 1e-12

    def directed(self, route: Route, k: int) -> int:
        """Directed edge of the k-th step of a route."""
        e = route.edges[k]
        return 2 * e if self.tail[2 * e] == route.nodes[k] else 2 * e + 1

    def last_directed(self, route: Route) -> int | None:
        return self.directed(route, len(route.edges) - 1) if route.edges else None


def dijkstra(graph: RoadGraph, start: int, incoming: int | None = None,
             targets: set[int] | None = None) -> tuple[F64, np.ndarray]:
    """Length of the shortest walk from ``start`` ending with each directed edge, and the
    directed edge before it (-1: first). ``incoming`` is the directed edge that brought the
    platform to ``start`` (it limits the first turn). With ``targets`` the search stops at the
    first (nearest) target it settles; other distances are then incomplete.

    Ties (equal lengths within 1e-9 m) go to the smaller predecessor, so the result does not
    depend on the heap's insertion order.
    """
    dist = np.full(len(graph.lengths), np.inf)
    prev = np.full(len(graph.lengths), -1, dtype=np.int64)
    heap: list[tuple[float, int]] = []
    for d in graph.leaving[start]:
        if graph.can_follow(incoming, d):
            dist[d] = graph.lengths[d]
            heap.append((dist[d], d))
    heapq.heapify(heap)
    while heap:
        dd, d = heapq.heappop(heap)
        if dd > dist[d]:
            continue
        if targets is not None and d in targets:
            break
        for d2 in graph.leaving[graph.head[d]]:
            if not graph.can_follow(d, d2):
                continue
            nd = dd + graph.lengths[d2]
            if nd < dist[d2] - 1e-9:
                dist[d2], prev[d2] = nd, d
                heapq.heappush(heap, (nd, d2))
            elif abs(nd - dist[d2]) <= 1e-9 and prev[d2] >= 0 and d < prev[d2]:
                prev[d2] = d
    return dist, prev


def _walk_back(graph: RoadGraph, start: int, last: int, prev: np.ndarray) -> Route:
    steps = [last]
    while prev[steps[-1]] >= 0:
        steps.append(int(prev[steps[-1]]))
    steps.reverse()
    nodes = (start, *(int(graph.head[d]) for d in steps))
    return Route(nodes, tuple(d // 2 for d in steps))


def _best_ending(dist: F64, candidates: Sequence[int]) -> int | None:
    finite = [(dist[d], d) for d in candidates if np.isfinite(dist[d])]
    return min(finite)[1] if finite else None


def shortest_path(net: Network | RoadGraph, start: int, goal: int, *,
                  allowed: set[int] | None = None, incoming: int | None = None) -> Route:
    """Shortest walk from ``start`` to ``goal`` (Dijkstra on centreline lengths).

    Pass a :class:`RoadGraph` to limit turns (``incoming``: the directed edge just driven).
    When the limits leave no way, the walk is planned without them.
    """
    graph = net if isinstance(net, RoadGraph) else RoadGraph(net, allowed)
    if start == goal:
        return Route((start,), ())
    for g, inc in ((graph, incoming), (_relaxed(graph), None)):
        dist, prev = dijkstra(g, start, inc)
        last = _best_ending(dist, np.flatnonzero(g.head == goal))
        if last is not None:
            return _walk_back(g, start, last, prev)
    raise GeometryError(f"shortest_path: node {goal} cannot be reached from node {start}")


def path_along_edge(graph: RoadGraph, start: int, edge: int,
                    incoming: int | None = None) -> Route:
    """Shortest walk from ``start`` that ends by driving ``edge`` (either direction)."""
    dist, prev = dijkstra(graph, start, incoming, {2 * edge, 2 * edge + 1})
    last = _best_ending(dist, [2 * edge, 2 * edge + 1])
    if last is None:
        raise GeometryError(f"path_along_edge: edge {edge} cannot be reached from node {start}")
    return _walk_back(graph, start, last, prev)


def _relaxed(graph: RoadGraph) -> RoadGraph:
    """The same roads without turn limits (built once per graph)."""
    if graph.relaxed is None:
        allowed = {d // 2 for ds in graph.leaving for d in ds}
        graph.relaxed = RoadGraph(graph.net, allowed, 180.0)
    return graph.relaxed


def concat_routes(routes: Sequence[Route]) -> Route:
    """Join walks end to start."""
    nodes, edges = list(routes[0].nodes), list(routes[0].edges)
    for r in routes[1:]:
        if r.nodes[0] != nodes[-1]:
            raise GeometryError(f"concat_routes: a leg starts at node {r.nodes[0]}, the previous "
                                f"one ends at node {nodes[-1]}")
        nodes += r.nodes[1:]
        edges += r.edges
    return Route(tuple(nodes), tuple(edges))


def _graph_nodes(graph: RoadGraph) -> np.ndarray:
    return np.array([n for n, ds in enumerate(graph.leaving) if ds])


def random_tour(net: Network, n_waypoints: int, rng: np.random.Generator, *,
                start: int | None = None, allowed: set[int] | None = None,
                max_turn_deg: float = 180.0, close_loop: bool = False) -> Route:
    """Shortest paths through ``n_waypoints`` random nodes (a loop back to the start if asked).

    ``max_turn_deg`` < 180 forbids U-turns and turns sharper than that (a car's planner).
    """
    graph = RoadGraph(net, allowed, max_turn_deg)
    nodes = _graph_nodes(graph)
    here = int(rng.choice(nodes)) if start is None else start
    walk = [Route((here,), ())]
    goals = [int(rng.choice(nodes)) for _ in range(n_waypoints)] + ([here] if close_loop else [])
    for goal in goals:
        inc = graph.last_directed(walk[-1]) if walk[-1].edges else None
        walk.append(shortest_path(graph, walk[-1].nodes[-1], goal, incoming=inc))
    return concat_routes(walk)


def covering_tour(net: Network, rng: np.random.Generator, *, edges: set[int] | None = None,
                  allowed: set[int] | None = None, start: int | None = None,
                  max_turn_deg: float = 180.0, incoming: int | None = None) -> Route:
    """A walk that drives every edge in ``edges`` (default: all allowed) at least once.

    Greedy: take a random untravelled edge at the current node when the turn allows it, else
    drive the shortest way to (and along) the nearest untravelled edge.
    """
    graph = RoadGraph(net, allowed, max_turn_deg)
    todo = {d // 2 for ds in graph.leaving for d in ds}
    todo = todo if edges is None else todo & set(edges)
    here = int(rng.choice(sorted({int(graph.tail[2 * e]) for e in todo}))) if start is None \
        else start
    walk = [Route((here,), ())]
    last = incoming
    while todo:
        leg = _next_uncovered(graph, walk[-1].nodes[-1], last, todo, rng)
        walk.append(leg)
        last = graph.last_directed(leg)
        todo -= set(leg.edges)
    return concat_routes(walk)


def _next_uncovered(graph: RoadGraph, here: int, last: int | None, todo: set[int],
                    rng: np.random.Generator) -> Route:
    local = [d for d in graph.leaving[here] if d // 2 in todo and graph.can_follow(last, d)]
    if local:
        d = local[int(rng.integers(len(local)))]
        return Route((here, int(graph.head[d])), (d // 2,))
    candidates = [d for e in sorted(todo) for d in (2 * e, 2 * e + 1)]
    for g, inc in ((graph, last), (_relaxed(graph), None)):
        dist, prev = dijkstra(g, here, inc, set(candidates))
        best = _best_ending(dist, candidates)
        if best is not None:
            return _walk_back(g, here, best, prev)
    raise GeometryError(f"covering_tour: edges {sorted(todo)} cannot be reached")


def truncate_route(net: Network, route: Route, max_length_m: float) -> Route:
    """The first edges of ``route`` up to the one that reaches ``max_length_m``."""
    cum = np.cumsum(edge_lengths(net)[list(route.edges)]) if route.edges else np.zeros(0)
    n = int(np.searchsorted(cum, max_length_m) + 1)
    n = min(n, len(route.edges))
    return Route(route.nodes[: n + 1], route.edges[:n])


def split_route(route: Route, n_parts: int, net: Network) -> list[Route]:
    """Cut a walk into ``n_parts`` consecutive walks of about equal length."""
    cum = np.cumsum(edge_lengths(net)[list(route.edges)])
    cuts = [0] + [int(np.searchsorted(cum, cum[-1] * k / n_parts)) + 1
                  for k in range(1, n_parts)] + [len(route.edges)]
    return [Route(route.nodes[a : b + 1], route.edges[a:b]) for a, b in pairwise(cuts)]


# ------------------------------------------------------------------------------ lanes
@dataclass(frozen=True)
class LaneSpec:
    """Where on a road the platform drives, as an offset to the right of the centreline.

    ``mode``: "right" (centre of the right lane, +width/4), "left" (-width/4), "center" (0),
    "sidewalk" (beside the carriageway, +(width/2 + sidewalk_m/2)), "fixed" (``fixed_m``).
    ``extra_m`` is added to every offset (e.g. a different line taken by a test run).
    """

    mode: str = "right"
    sidewalk_m: float = 3.0
    fixed_m: float = 0.0
    extra_m: float = 0.0

    def offset(self, width: float) -> float:
        table: dict[str, Callable[[float], float]] = {
            "right": lambda w: w / 4,
            "left": lambda w: -w / 4,
            "center": lambda w: 0.0,
            "sidewalk": lambda w: w / 2 + self.sidewalk_m / 2,
            "fixed": lambda w: self.fixed_m,
        }
        if self.mode not in table:
            raise ConfigError(f"LaneSpec.mode: expected one of {sorted(table)}, got {self.mode!r}")
        return table[self.mode](width) + self.extra_m


def route_polyline(net: Network, route: Route) -> tuple[F64, np.ndarray, np.ndarray]:
    """Centreline points (P, 2), junction flags (P,) and the edge of every segment (P-1,)."""
    if not route.edges:
        raise GeometryError("route_polyline: the route has no edge")
    pts, junction, seg_edge = [], [], []
    for i, e in enumerate(route.edges):
        edge = net.edges[e]
        line = np.asarray(edge.centerline_p2, dtype=np.float64)
        if (edge.a, edge.b) == (route.nodes[i + 1], route.nodes[i]) and edge.a != edge.b:
            line = line[::-1]
        elif (edge.a, edge.b) != (route.nodes[i], route.nodes[i + 1]):
            raise GeometryError(f"route_polyline: edge {e} does not join nodes "
                                f"{route.nodes[i]} and {route.nodes[i + 1]}")
        pts.append(line if i == 0 else line[1:])
        flags = np.zeros(len(line), dtype=bool)
        flags[[0, -1]] = True
        junction.append(flags if i == 0 else flags[1:])
        seg_edge.append(np.full(len(line) - 1, e))
    return np.concatenate(pts), np.concatenate(junction), np.concatenate(seg_edge)


@dataclass(frozen=True)
class PathParams:
    """How a route becomes a path: lane, corner and turnaround radii, sampling step."""

    lane: LaneSpec = LaneSpec()
    corner_radius_m: float = 6.0
    uturn_radius_m: float = 5.0
    ds_m: float = 0.1
    keep_on_road: bool = True  # tighten corners whose fillet would cut across the curb corner
    min_corner_radius_m: float = 1.0


def route_to_path(net: Network, route: Route, params: PathParams = PathParams()) -> Path2D:
    """Centreline -> lane offset (per edge width) -> blended corners -> Path2D."""
    xy, junction, seg_edge = route_polyline(net, route)
    widths = np.array([net.edges[e].width for e in seg_edge])
    seg_d = np.array([params.lane.offset(w) for w in widths])
    off_xy, corner, cap = offset_polyline(xy, junction, seg_d, params.uturn_radius_m,
                                          widths / 2 if params.keep_on_road else None)
    radius = np.clip(cap, params.min_corner_radius_m, params.corner_radius_m)
    return blend_corners(off_xy, corner, radius, params.ds_m)
