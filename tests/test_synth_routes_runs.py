"""Train/test run design: overlap, differences, detours, distances to the training poses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from leader.errors import ConfigError, GeometryError
from synth.motion.platform import platform_preset, simulate
from synth.motion.routes import RoadGraph, edge_lengths
from synth.motion.runs import (
    RunPlanParams,
    choose_detour_edges,
    detour_gap,
    distance_histogram,
    distance_to_training,
    plan_distances,
    plan_runs,
    season_from_name,
    start_time_from_name,
)
from synth.world.roads import RoadParams, generate_roads
from synth.world.terrain import generate_terrain

TRAIN = ("2012-01-22", "2012-02-02", "2012-02-18", "2012-05-11")
TEST = ("2012-02-12", "2012-02-19", "2012-03-31", "2012-05-26")


@pytest.fixture(scope="module")
def roads():
    return generate_roads(RoadParams(3, 3, 50.0, (-75.0, -75.0)), np.random.default_rng(4))


@pytest.fixture(scope="module", params=["segway", "car"])
def plans(request, roads):
    params = RunPlanParams(TRAIN, TEST, platform=request.param)
    return plan_runs(None, roads, None, params, seed=11)


def samples(path, step: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    s = np.arange(0.0, path.length, step)
    return path.position(s), path.heading(s)


def test_names_splits_times_seasons(plans) -> None:
    assert [p.name for p in plans] == list(TRAIN + TEST)
    assert [p.split for p in plans] == ["train"] * 4 + ["test"] * 4
    assert plans[0].start_time_us == start_time_from_name("2012-01-22", 0)
    assert [p.season_index for p in plans] == [0, 0, 0, 1, 0, 0, 1, 1]
    assert len({p.seed for p in plans}) == len(plans)


def test_training_runs_cover_every_road_but_the_detours(plans, roads) -> None:
    detours = set(plans[-1].detour_edges)
    assert detours, "the last test run takes detours"
    used = set().union(*(set(p.route.edges) for p in plans if p.split == "train"))
    assert not used & detours
    plat = platform_preset(plans[0].platform)
    if plat.max_turn_deg >= 180:
        assert used | detours == set(range(len(roads.edges)))


def test_test_poses_overlap_the_training_poses(plans) -> None:
    dists = plan_distances(plans)
    for name, d in dists.items():
        if name == TEST[-1]:
            continue
        assert np.mean(d < 5.0) > 0.95 and np.median(d) < 2.0, name
    assert np.mean(dists[TEST[-1]] < 5.0) > 0.85


def test_test_runs_differ_from_training_runs(plans) -> None:
    train_xy, train_h = map(np.concatenate, zip(*(samples(p.path) for p in plans
                                                 if p.split == "train"), strict=True))
    tree = cKDTree(train_xy)
    reversed_runs = [p for p in plans if p.split == "test" and p.direction == -1]
    assert reversed_runs
    for p in reversed_runs:
        xy, h = samples(p.path)
        near = tree.query_ball_point(xy, 9.0)  # the other side of a road, or the same side
        opposite = [np.any(np.cos(hk - train_h[idx]) < -0.9) for hk, idx in zip(h, near,
                                                                             strict=True)]
        assert np.mean(opposite) > 0.9  # the same places, passed with the opposite heading
    shift = platform_preset(plans[0].platform).lateral_shift_m[1]
    for p in plans:
        if p.split == "test":
            assert abs(p.lane.extra_m) == pytest.approx(shift)  # another line across the road


def test_some_test_frames_are_10_to_19_m_from_training(plans) -> None:
    d = plan_distances(plans)[TEST[-1]]
    far = (d >= 10.0) & (d <= 19.0)
    assert far.sum() * 0.5 > 5.0  # more than 5 m of the run
    report = distance_histogram(d)
    assert report["10-19"] > 0 and report["p50"] < 3.0


def test_planning_is_deterministic(roads) -> None:
    params = RunPlanParams(TRAIN[:2], TEST[:2], platform="segway")
    a = plan_runs(None, roads, None, params, seed=5)
    b = plan_runs(None, roads, None, params, seed=5)
    c = plan_runs(None, roads, None, params, seed=6)
    assert [p.route for p in a] == [p.route for p in b]
    for pa, pb in zip(a, b, strict=True):
        np.testing.assert_array_equal(pa.path.xy_m2, pb.path.xy_m2)
    assert [p.route for p in a] != [p.route for p in c]


def test_car_runs_never_turn_back(roads) -> None:
    plans = plan_runs(None, roads, None, RunPlanParams(TRAIN[:2], TEST, platform="car"), 3)
    graph = RoadGraph(roads, None, platform_preset("car").max_turn_deg)
    for p in plans:
        assert p.uturns == 0
        for k in range(len(p.route.edges) - 1):
            assert graph.can_follow(graph.directed(p.route, k), graph.directed(p.route, k + 1))
        car = platform_preset("car")
        wander = RunPlanParams(TRAIN, TEST).test_wander_m  # an offset tightens a turn
        assert np.abs(p.path.curvature_m).max() <= 1.0 / (car.min_turn_radius_m - wander)
        clearance = roads.clearance(p.path.xy_m2)  # corners kept on the carriageway
        assert np.mean(clearance < -0.3 + 1e-6) > 0.995 and clearance.max() < 0.5


def test_segway_test_runs_turn_round(roads) -> None:
    plans = plan_runs(None, roads, None, RunPlanParams(TRAIN[:2], TEST, platform="segway"), 3)
    assert all(p.uturns >= 2 for p in plans if p.split == "test")


def test_max_length_and_split_coverage(roads) -> None:
    params = RunPlanParams(TRAIN, TEST[:1], max_length_m=300.0, train_coverage="each",
                           n_detour_edges=0)
    plans = plan_runs(None, roads, None, params, seed=1)
    lengths = edge_lengths(roads)
    for p in plans:
        assert 300.0 - 1e-9 <= p.route.length(roads) < 300.0 + lengths.max() + 1e-9
    split = plan_runs(None, roads, None, RunPlanParams(TRAIN, TEST[:1], train_coverage="split"),
                      seed=1)
    covered = set().union(*(set(p.route.edges) for p in split if p.split == "train"))
    assert covered | set(split[-1].detour_edges) == set(range(len(roads.edges)))


def test_detour_edges_keep_the_network_connected_and_far(roads) -> None:
    rng = np.random.default_rng(0)
    chosen = choose_detour_edges(roads, 3, (12.0, 22.0), rng)
    assert len(chosen) == 3
    rest = sorted(set(range(len(roads.edges))) - set(chosen))
    for e in chosen:
        assert detour_gap(roads, e, rest) >= 12.0
    graph = RoadGraph(roads, set(rest))
    assert all(graph.leaving[n] for n in range(len(roads.nodes_k2)))


def test_distance_to_training_matches_brute_force() -> None:
    rng = np.random.default_rng(0)
    test_xy, train_xy = rng.uniform(-50, 50, (200, 3)), rng.uniform(-50, 50, (500, 2))
    d = distance_to_training(test_xy, train_xy)
    brute = np.linalg.norm(test_xy[:, None, :2] - train_xy[None], axis=2).min(axis=1)
    np.testing.assert_allclose(d, brute, atol=1e-12)
    with pytest.raises(GeometryError):
        distance_to_training(test_xy, np.zeros((0, 2)))


def test_names_and_params_validation() -> None:
    assert start_time_from_name("2019-01-11-14-02-26-radar-oxford-10k", 0) == \
        1547215346 * 1_000_000
    assert start_time_from_name("run_a", 42) == 42
    assert season_from_name("2012-07-01", 9) == 2 and season_from_name("x", 9) == 9
    with pytest.raises(ConfigError):
        RunPlanParams(("a",), ("a",))
    with pytest.raises(ConfigError):
        RunPlanParams(("a",), ("b",), season_indices=(0,))


@pytest.mark.slow
def test_driven_runs_keep_the_design(roads) -> None:
    """Drive a train and the detour test run: the recorded poses keep overlap and detours."""
    terrain = generate_terrain((-110.0, -110.0, 110.0, 110.0), 2.0, seed=3)
    params = RunPlanParams(TRAIN[:1], TEST[-1:], platform="car")
    plans = plan_runs(None, roads, None, params, seed=2)
    driven = {p.name: simulate(p.path, terrain, platform_preset("car"), seed=p.seed,
                               record_hz=10, start_time_us=p.start_time_us).trajectory
              for p in plans}
    train_xy = driven[TRAIN[0]].positions_n3
    d = distance_to_training(driven[TEST[-1]].positions_n3, train_xy)
    planned = plan_distances(plans, 1.0)[TEST[-1]]
    assert driven[TEST[-1]].times_us[0] == plans[-1].start_time_us
    assert np.percentile(d, 50) < 3.0 and d.max() > 10.0
    assert abs(np.percentile(d, 90) - np.percentile(planned, 90)) < 2.0
