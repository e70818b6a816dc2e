"""Route planning on the road graph, lane offsets, corner blending and Path2D."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from leader.errors import GeometryError
from synth.motion.routes import (
    LaneSpec,
    Path2D,
    PathParams,
    RoadGraph,
    Route,
    blend_corners,
    covering_tour,
    edge_lengths,
    offset_path,
    random_tour,
    route_to_path,
    shortest_path,
    split_route,
    truncate_route,
    wander_offsets,
)
from synth.world.roads import RoadEdge, RoadNetwork


def grid_network(nx: int = 3, ny: int = 3, block: float = 40.0, width: float = 8.0) -> RoadNetwork:
    """(nx+1) x (ny+1) junctions joined by straight streets."""
    nodes = np.array([[i * block, j * block] for j in range(ny + 1) for i in range(nx + 1)])
    edges = []
    for j in range(ny + 1):
        for i in range(nx + 1):
            k = j * (nx + 1) + i
            if i < nx:
                edges.append(RoadEdge(k, k + 1, nodes[[k, k + 1]], width, "grid"))
            if j < ny:
                edges.append(RoadEdge(k, k + nx + 1, nodes[[k, k + nx + 1]], width, "grid"))
    return RoadNetwork(nodes, edges)


def hand_graph() -> RoadNetwork:
    """A small irregular graph: a detour 0-3-2 that is longer than 0-1-2, a bent edge, a dead
    end at node 5 and two equally long ways from 0 to 4."""
    nodes = np.array([[0, 0], [10, 0], [20, 0], [10, 8], [10, -10], [30, 0]], dtype=float)

    def line(a: int, b: int) -> np.ndarray:
        return nodes[[a, b]]

    bent = np.array([[0, 0], [5, -8], [10, -10]], dtype=float)  # 0 -> 4, length ~ 9.43 + 5.39
    edges = [
        RoadEdge(0, 1, line(0, 1), 8.0, "grid"),  # 0
        RoadEdge(1, 2, line(1, 2), 8.0, "grid"),  # 1
        RoadEdge(0, 3, line(0, 3), 8.0, "grid"),  # 2
        RoadEdge(3, 2, line(3, 2), 8.0, "grid"),  # 3
        RoadEdge(0, 4, bent, 8.0, "curved"),  # 4
        RoadEdge(1, 4, line(1, 4), 8.0, "grid"),  # 5
        RoadEdge(2, 5, line(2, 5), 8.0, "grid"),  # 6 (dead end)
    ]
    return RoadNetwork(nodes, edges)


def brute_force_shortest(net: RoadNetwork, start: int, goal: int) -> float:
    lengths = edge_lengths(net)
    best = np.inf
    for r in range(1, len(net.edges) + 1):
        for combo in itertools.permutations(range(len(net.edges)), r):
            here, total = start, 0.0
            for e in combo:
                a, b = net.edges[e].a, net.edges[e].b
                if here not in (a, b):
                    break
                here, total = (b if here == a else a), total + lengths[e]
            else:
                if here == goal:
                    best = min(best, total)
        if r >= 4:
            break
    return best


# ----------------------------------------------------------------------------- graph planning
@pytest.mark.parametrize(("start", "goal"), [(0, 2), (0, 5), (3, 4), (4, 5), (5, 3)])
def test_shortest_path_matches_brute_force(start: int, goal: int) -> None:
    net = hand_graph()
    route = shortest_path(net, start, goal)
    assert route.nodes[0] == start and route.nodes[-1] == goal
    assert route.length(net) == pytest.approx(brute_force_shortest(net, start, goal), abs=1e-9)


def test_shortest_path_known_answer_and_walk_consistency() -> None:
    net = hand_graph()
    route = shortest_path(net, 0, 5)
    assert route.edges == (0, 1, 6) and route.nodes == (0, 1, 2, 5)
    for k, e in enumerate(route.edges):
        assert {net.edges[e].a, net.edges[e].b} == {route.nodes[k], route.nodes[k + 1]}


def test_shortest_path_ties_are_deterministic() -> None:
    net = grid_network(2, 2)
    # corner to corner: six equally long ways
    routes = {shortest_path(net, 0, 8) for _ in range(5)}
    assert len(routes) == 1
    (route,) = routes
    assert route.length(net) == pytest.approx(160.0)


def test_unreachable_goal_raises() -> None:
    net = hand_graph()
    with pytest.raises(GeometryError):
        shortest_path(net, 0, 5, allowed={0, 1, 2, 3})


def test_turn_limit_forbids_uturns_and_sharp_turns() -> None:
    net = grid_network(3, 3)
    graph = RoadGraph(net, None, max_turn_deg=100.0)
    route = random_tour(net, 8, np.random.default_rng(3), max_turn_deg=100.0)
    assert route.uturns() == 0
    for k in range(len(route.edges) - 1):
        d1, d2 = graph.directed(route, k), graph.directed(route, k + 1)
        turn = np.degrees(np.arccos(np.clip(graph.u_in[d1] @ graph.u_out[d2], -1, 1)))
        assert turn <= 100.0 + 1e-9


def test_turn_limit_gives_a_longer_way_than_a_uturn() -> None:
    net = grid_network(2, 1)
    graph = RoadGraph(net, None, max_turn_deg=100.0)
    came = 2 * 0  # drove edge 0 from node 0 to node 1
    route = shortest_path(graph, 1, 0, incoming=came)
    assert route.edges[0] != 0 and route.length(net) > 40.0


def test_covering_tour_drives_every_edge() -> None:
    net = hand_graph()
    route = covering_tour(net, np.random.default_rng(0))
    assert set(route.edges) == set(range(len(net.edges)))
    for k, e in enumerate(route.edges):
        assert {net.edges[e].a, net.edges[e].b} == {route.nodes[k], route.nodes[k + 1]}


def test_random_tour_is_seeded_and_loops_close() -> None:
    net = grid_network(3, 2)
    a = random_tour(net, 5, np.random.default_rng(7), close_loop=True)
    b = random_tour(net, 5, np.random.default_rng(7), close_loop=True)
    c = random_tour(net, 5, np.random.default_rng(8), close_loop=True)
    assert a == b and a != c
    assert a.nodes[0] == a.nodes[-1]


def test_reverse_truncate_split() -> None:
    net = grid_network(3, 3)
    route = covering_tour(net, np.random.default_rng(1))
    rev = route.reversed()
    assert rev.nodes == route.nodes[::-1] and rev.edges == route.edges[::-1]
    assert rev.reversed() == route
    short = truncate_route(net, route, 100.0)
    assert 100.0 <= short.length(net) < 140.0 and short.nodes == route.nodes[: len(short.nodes)]
    parts = split_route(route, 3, net)
    assert sum(p.length(net) for p in parts) == pytest.approx(route.length(net))
    assert parts[0].nodes[0] == route.nodes[0] and parts[-1].nodes[-1] == route.nodes[-1]


# ----------------------------------------------------------------------------- lanes and paths
def straight_network(width: float = 8.0) -> RoadNetwork:
    nodes = np.array([[0.0, 0.0], [50.0, 0.0]])
    return RoadNetwork(nodes, [RoadEdge(0, 1, nodes.copy(), width, "grid")])


def test_lane_offset_is_on_the_right_and_reversal_swaps_sides() -> None:
    net = straight_network(8.0)
    fwd = route_to_path(net, Route((0, 1), (0,)), PathParams(LaneSpec("right")))
    rev = route_to_path(net, Route((1, 0), (0,)), PathParams(LaneSpec("right")))
    # driving +x the right-hand side is -y; driving -x it is +y
    np.testing.assert_allclose(fwd.xy_m2[:, 1], -2.0, atol=1e-9)
    np.testing.assert_allclose(rev.xy_m2[:, 1], 2.0, atol=1e-9)
    assert np.cos(fwd.heading_m).min() > 0.999 and np.cos(rev.heading_m).max() < -0.999
    sidewalk = route_to_path(net, Route((0, 1), (0,)), PathParams(LaneSpec("sidewalk",
                                                                           sidewalk_m=3.0)))
    np.testing.assert_allclose(sidewalk.xy_m2[:, 1], -5.5, atol=1e-9)
    shifted = route_to_path(net, Route((0, 1), (0,)), PathParams(LaneSpec("left", extra_m=0.5)))
    np.testing.assert_allclose(shifted.xy_m2[:, 1], 1.5, atol=1e-9)


def test_uturn_is_a_semicircle_of_the_lane_offset() -> None:
    net = straight_network(8.0)
    path = route_to_path(net, Route((0, 1, 0), (0, 0)),
                         PathParams(LaneSpec("right"), corner_radius_m=1.5, uturn_radius_m=1.0))
    assert path.xy_m2[:, 0].max() == pytest.approx(52.0, abs=1e-3)  # radius 2 beyond the end
    assert np.abs(path.curvature_m).max() == pytest.approx(0.5, rel=0.02)
    assert path.xy_m2[-1, 1] == pytest.approx(2.0, abs=1e-6)
    assert path.heading_m[-1] - path.heading_m[0] == pytest.approx(np.pi, abs=1e-6)


def test_grid_corners_blend_with_bounded_curvature() -> None:
    net = grid_network(3, 3)
    route = covering_tour(net, np.random.default_rng(2), max_turn_deg=100.0)
    for lane, radius in (("right", 6.0), ("center", 1.5), ("left", 4.0)):
        params = PathParams(LaneSpec(lane), corner_radius_m=radius, keep_on_road=False)
        path = route_to_path(net, route, params)
        assert np.abs(path.curvature_m).max() <= 1.0 / radius + 1e-9
        numeric = Path2D.from_points(path.xy_m2, 0.1)  # from positions alone
        assert np.abs(numeric.curvature_m).max() <= 1.05 / radius
        assert np.linalg.norm(np.diff(path.xy_m2, axis=0), axis=1).max() <= 0.1 + 1e-9


def test_corners_tighten_to_stay_on_the_carriageway() -> None:
    net = grid_network(3, 3, width=8.0)
    route = covering_tour(net, np.random.default_rng(2), max_turn_deg=100.0)
    lane = LaneSpec("right", extra_m=1.0)  # 3 m right of the centre of an 8 m road
    loose = route_to_path(net, route, PathParams(lane, 8.0, keep_on_road=False))
    tight = route_to_path(net, route, PathParams(lane, 8.0, keep_on_road=True))
    assert net.clearance(loose.xy_m2).max() > 0.5  # right turns cut across the curb corner
    assert net.clearance(tight.xy_m2).max() < -0.3 + 1e-6
    # the tightened right turns: (w/2 - margin - d) / (1 - cos 45 deg) = 2.39 m
    assert np.abs(tight.curvature_m).max() == pytest.approx(1 / 2.39, rel=0.01)


def test_curved_road_keeps_its_own_curvature() -> None:
    t = np.linspace(0, np.pi / 2, 25)
    arc = np.stack([30 * np.sin(t), 30 - 30 * np.cos(t)], 1)  # radius 30 m quarter circle
    net = RoadNetwork(arc[[0, -1]], [RoadEdge(0, 1, arc, 8.0, "curved")])
    path = route_to_path(net, Route((0, 1), (0,)), PathParams(LaneSpec("center")))
    inner = path.curvature_m[(path.s_m > 3) & (path.s_m < path.length - 3)]
    np.testing.assert_allclose(inner, 1 / 30, rtol=0.01)


polylines = st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=7)


@given(polylines, st.floats(0.5, 8.0))
def test_blend_corners_starts_and_ends_on_the_polyline(pts: list, radius: float) -> None:
    xy = np.array(pts, dtype=np.float64)
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assume(seg.min() >= 0.5)
    u = np.diff(xy, axis=0) / seg[:, None]
    # near-reversals are turnarounds, handled by offset_polyline
    assume(len(u) == 1 or not ((u[:-1] * u[1:]).sum(1) < -0.95).any())
    path = blend_corners(xy, np.ones(len(xy), dtype=bool), radius)
    np.testing.assert_allclose(path.xy_m2[0], xy[0], atol=1e-9)
    np.testing.assert_allclose(path.xy_m2[-1], xy[-1], atol=1e-6)
    assert path.length <= seg.sum() + 1e-6
    step = np.diff(path.heading_m)
    assert np.abs(step).max() <= np.abs(path.curvature_m).max() * 0.1 + 1e-9


def test_path_queries_and_reversal() -> None:
    t = np.linspace(0, 2 * np.pi, 400)
    path = Path2D.from_points(np.stack([10 * np.cos(t), 10 * np.sin(t)], 1), 0.1)
    assert path.length == pytest.approx(2 * np.pi * 10, rel=1e-3)
    inner = (path.s_m > 2) & (path.s_m < path.length - 2)
    assert path.curvature_m[inner].mean() == pytest.approx(0.1, rel=1e-3)
    s = path.nearest_s(np.array([0.0, 12.0]), 10.0, 20.0)
    assert s == pytest.approx(np.pi / 2 * 10, abs=0.05)
    rev = path.reversed()
    np.testing.assert_allclose(rev.position(0.0), path.position(path.length))
    np.testing.assert_allclose(rev.curvature_m, -path.curvature_m[::-1])
    with pytest.raises(GeometryError):
        Path2D(np.array([0.0, 0.0]), np.zeros((2, 2)), np.zeros(2), np.zeros(2))


def test_wander_is_bounded_and_fades_in_tight_turns() -> None:
    s = np.arange(0, 300, 0.1)
    rng = np.random.default_rng(0)
    curv = np.where((s > 140) & (s < 160), 1.0, 0.0)
    w = wander_offsets(s, 0.6, 50.0, rng, curvature_m=curv)
    assert np.abs(w).max() <= 0.6 + 1e-12
    assert np.abs(w[(s > 140) & (s < 160)]).max() == 0.0
    assert np.abs(w[s < 100]).max() > 0.2


def test_offset_path_shifts_to_the_right() -> None:
    path = Path2D.from_points(np.stack([np.linspace(0, 20, 201), np.zeros(201)], 1))
    moved = offset_path(path, 1.5)
    np.testing.assert_allclose(moved.xy_m2[:, 1], -1.5, atol=1e-9)
