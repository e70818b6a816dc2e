"""Road network of the synthetic city: junction nodes joined by polyline edges.

The network is a regular grid of streets (repeated, symmetric blocks make places look alike),
with some edges bent into curves, some removed (dead ends, large blocks for squares and parks)
and some diagonal curved roads across a block (five-way junctions).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from leader.errors import GeometryError

F64 = NDArray[np.float64]


@dataclass
class RoadEdge:
    """One road between two nodes; ``centerline_p2`` runs from ``nodes[a]`` to ``nodes[b]``."""

    a: int
    b: int
    centerline_p2: np.ndarray
    width: float
    kind: str  # "grid" | "curved"

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.centerline_p2, axis=0), axis=1).sum())


@dataclass
class RoadNetwork:
    """Junctions / dead ends ``nodes_k2`` and the edges joining them (undirected)."""

    nodes_k2: np.ndarray
    edges: list[RoadEdge]
    _adjacency: dict[int, list[tuple[int, int]]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )
    _seg_index: _SegmentIndex | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.nodes_k2 = np.asarray(self.nodes_k2, dtype=np.float64).reshape(-1, 2)
        self._adjacency = {k: [] for k in range(len(self.nodes_k2))}
        for i, e in enumerate(self.edges):
            self._adjacency[e.a].append((i, e.b))
            self._adjacency[e.b].append((i, e.a))

    def neighbours(self, node: int) -> list[tuple[int, int]]:
        """(edge index, other node) for every edge at ``node``."""
        return list(self._adjacency[node])

    def degree(self, node: int) -> int:
        return len(self._adjacency[node])

    def segments(self) -> tuple[F64, F64, F64, np.ndarray]:
        """All centreline segments: starts (S,2), ends (S,2), half widths (S,), edge ids (S,)."""
        starts, ends, half, ids = [], [], [], []
        for i, e in enumerate(self.edges):
            p = e.centerline_p2
            starts.append(p[:-1])
            ends.append(p[1:])
            half.append(np.full(len(p) - 1, e.width / 2.0))
            ids.append(np.full(len(p) - 1, i, dtype=np.int64))
        cat = np.concatenate
        return cat(starts), cat(ends), cat(half), cat(ids)

    def distance(self, xy_n2: ArrayLike, exclude_edge: int | None = None) -> tuple[F64, np.ndarray]:
        """Distance from (N, 2) points to the nearest centreline and that edge's index.

        ``exclude_edge`` ignores one edge (e.g. "how far is this parked car from other roads").
        """
        return self._index().query(xy_n2, exclude_edge, half_widths=False)

    def clearance(self, xy_n2: ArrayLike, exclude_edge: int | None = None) -> F64:
        """min over edges of (distance to centreline - half width): < 0 on a carriageway."""
        return self._index().query(xy_n2, exclude_edge, half_widths=True)[0]

    def _index(self) -> _SegmentIndex:
        if self._seg_index is None:
            self._seg_index = _SegmentIndex(*self.segments())
        return self._seg_index


class _SegmentIndex:
    """Exact point-to-polyline distances via a KD-tree on the midpoints of short pieces.

    Segments are cut into pieces of at most ``piece`` metres; the nearest piece has its midpoint
    within d + piece/2 of the query, so a candidate set reaching that far is exact. Candidate
    sets that do not reach far enough are enlarged until they do.
    """

    def __init__(self, a: F64, b: F64, half: F64, ids: np.ndarray, piece: float = 4.0) -> None:
        n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / piece), 1).astype(np.int64)
        rep = np.repeat(np.arange(len(a)), n)
        k = np.arange(len(rep)) - np.repeat(np.cumsum(n) - n, n)
        f0, f1 = k / n[rep], (k + 1) / n[rep]
        d = b[rep] - a[rep]
        self.a = a[rep] + f0[:, None] * d
        self.b = a[rep] + f1[:, None] * d
        self.half, self.ids = half[rep], ids[rep]
        self.reach = 0.5 * float(np.linalg.norm(self.b - self.a, axis=1).max())
        self.tree = cKDTree(0.5 * (self.a + self.b))

    def _exact(self, xy: F64, cand: np.ndarray) -> F64:
        a, ab = self.a[cand], self.b[cand] - self.a[cand]
        t = np.clip(((xy[:, None] - a) * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-24), 0, 1)
        return np.linalg.norm(xy[:, None] - (a + t[..., None] * ab), axis=-1)

    def query(self, xy_n2: ArrayLike, exclude: int | None, half_widths: bool) -> tuple[F64,
                                                                                     np.ndarray]:
        xy = np.asarray(xy_n2, dtype=np.float64).reshape(-1, 2)
        out_d = np.empty(len(xy))
        out_e = np.empty(len(xy), dtype=np.int64)
        todo = np.arange(len(xy))
        k = min(16, len(self.ids))
        while len(todo):
            r, cand = self.tree.query(xy[todo], k=k)
            r, cand = r.reshape(len(todo), -1), cand.reshape(len(todo), -1)
            d = self._exact(xy[todo], cand)
            if half_widths:
                d = d - self.half[cand]
            if exclude is not None:
                d = np.where(self.ids[cand] == exclude, np.inf, d)
            best = d.argmin(axis=1)
            dmin = d[np.arange(len(todo)), best]
            slack = self.half.max() if half_widths else 0.0
            done = (r[:, -1] >= dmin + slack + self.reach) | (k >= len(self.ids))
            out_d[todo[done]] = dmin[done]
            out_e[todo[done]] = self.ids[cand[np.arange(len(todo)), best]][done]
            todo = todo[~done]
            k = min(4 * k, len(self.ids))
        return out_d, out_e


def _bent_polyline(p0: F64, p1: F64, bulge: float, n: int) -> F64:
    """Polyline from p0 to p1 bulging sideways by ``bulge`` (half a sine period)."""
    s = np.linspace(0.0, 1.0, n)
    d = p1 - p0
    normal = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-12)
    pts = p0 + s[:, None] * d + (bulge * np.sin(np.pi * s))[:, None] * normal
    pts[0], pts[-1] = p0, p1
    return pts


def _s_curve(p0: F64, p1: F64, amplitude: float, n: int) -> F64:
    """Diagonal S-shaped polyline from p0 to p1 (a full sine period sideways)."""
    s = np.linspace(0.0, 1.0, n)
    d = p1 - p0
    normal = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-12)
    pts = p0 + s[:, None] * d + (amplitude * np.sin(2 * np.pi * s))[:, None] * normal
    pts[0], pts[-1] = p0, p1
    return pts


@dataclass(frozen=True)
class RoadParams:
    """Layout of the street grid (metres) and how many of its edges are altered."""

    n_blocks_x: int
    n_blocks_y: int
    block_size: float
    origin_xy: tuple[float, float] = (0.0, 0.0)
    street_width: float = 8.0
    avenue_width: float = 12.0
    avenue_every: int = 3
    bend_fraction: float = 0.12
    remove_fraction: float = 0.06
    diagonal_fraction: float = 0.08
    curve_point_spacing: float = 4.0


def _grid_nodes(p: RoadParams) -> F64:
    ii, jj = np.meshgrid(np.arange(p.n_blocks_x + 1), np.arange(p.n_blocks_y + 1), indexing="xy")
    xy = np.column_stack([ii.ravel(), jj.ravel()]).astype(np.float64) * p.block_size
    return xy + np.asarray(p.origin_xy, dtype=np.float64)


def _grid_edges(p: RoadParams) -> list[tuple[int, int, float]]:
    """(a, b, width) of every grid street; every ``avenue_every``-th line is an avenue."""
    nx = p.n_blocks_x + 1
    out = []
    for j in range(p.n_blocks_y + 1):
        width = p.avenue_width if j % p.avenue_every == 0 else p.street_width
        out += [(j * nx + i, j * nx + i + 1, width) for i in range(p.n_blocks_x)]
    for i in range(nx):
        width = p.avenue_width if i % p.avenue_every == 0 else p.street_width
        out += [(j * nx + i, (j + 1) * nx + i, width) for j in range(p.n_blocks_y)]
    return out


def component_roots(n_nodes: int, pairs: Iterable[tuple[int, int]]) -> list[int]:
    """Union-find: the representative node of every node's connected component."""
    parent = list(range(n_nodes))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in pairs:
        parent[find(a)] = find(b)
    return [find(x) for x in range(n_nodes)]


def component_count(n_nodes: int, pairs: Iterable[tuple[int, int]],
                    nodes: Iterable[int] | None = None) -> int:
    """Connected components among ``nodes`` (all by default) joined by ``pairs``."""
    roots = component_roots(n_nodes, pairs)
    return len({roots[x] for x in (range(n_nodes) if nodes is None else nodes)})


def _keeps_connected(n_nodes: int, edges: list[tuple[int, int, float]], drop: int) -> bool:
    pairs = ((a, b) for k, (a, b, _) in enumerate(edges) if k != drop)
    return component_count(n_nodes, pairs) == 1


def generate_roads(params: RoadParams, rng: np.random.Generator) -> RoadNetwork:
    """Street grid with bent, removed and diagonal curved edges; connected by construction."""
    if params.n_blocks_x < 1 or params.n_blocks_y < 1:
        raise GeometryError("generate_roads: need at least one block in x and y")
    nodes = _grid_nodes(params)
    grid = _grid_edges(params)
    for k in rng.permutation(len(grid))[: int(params.remove_fraction * len(grid))]:
        if _keeps_connected(len(nodes), grid, int(k)):
            grid[int(k)] = (grid[int(k)][0], grid[int(k)][1], -1.0)
    grid = [g for g in grid if g[2] > 0]
    edges = []
    bent = rng.random(len(grid)) < params.bend_fraction
    for (a, b, width), bend in zip(grid, bent, strict=True):
        p0, p1 = nodes[a], nodes[b]
        if bend:
            n = max(int(np.linalg.norm(p1 - p0) / params.curve_point_spacing), 8)
            amp = rng.choice([-1.0, 1.0]) * rng.uniform(0.08, 0.15) * params.block_size
            edges.append(RoadEdge(a, b, _bent_polyline(p0, p1, amp, n), width, "curved"))
        else:
            edges.append(RoadEdge(a, b, np.stack([p0, p1]), width, "grid"))
    edges += _diagonals(params, nodes, rng)
    return RoadNetwork(nodes, edges)


def _diagonals(params: RoadParams, nodes: F64, rng: np.random.Generator) -> list[RoadEdge]:
    """Curved roads across randomly chosen blocks, corner to opposite corner."""
    nx = params.n_blocks_x + 1
    n_blocks = params.n_blocks_x * params.n_blocks_y
    chosen = rng.permutation(n_blocks)[: round(params.diagonal_fraction * n_blocks)]
    out = []
    for blk in sorted(int(c) for c in chosen):
        i, j = blk % params.n_blocks_x, blk // params.n_blocks_x
        if rng.random() < 0.5:
            a, b = j * nx + i, (j + 1) * nx + i + 1
        else:
            a, b = j * nx + i + 1, (j + 1) * nx + i
        p0, p1 = nodes[a], nodes[b]
        n = max(int(np.linalg.norm(p1 - p0) / params.curve_point_spacing), 12)
        amp = rng.uniform(0.05, 0.1) * params.block_size
        out.append(RoadEdge(a, b, _s_curve(p0, p1, amp, n), params.street_width, "curved"))
    return out
