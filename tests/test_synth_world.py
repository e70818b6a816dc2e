"""The synthetic city: terrain, roads, objects, determinism, seasons."""

from __future__ import annotations

from collections import Counter

import mujoco
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leader.errors import ConfigError
from synth.world import objects as ob
from synth.world.city import PRESETS, City, generate_city, preset
from synth.world.roads import RoadParams, generate_roads
from synth.world.scene import CityObject, Scene, Semantic, mesh_digest
from synth.world.seasons import CONSTRUCTION_SEASON, construction_lot, make_season
from synth.world.terrain import Terrain, generate_terrain


@pytest.fixture(scope="module")
def city() -> City:
    return generate_city(preset("tiny"), 0)


def digests(objs: list[CityObject]) -> dict[str, str]:
    return {o.name: mesh_digest(o.mesh) for o in objs}


# ----------------------------------------------------------------------------- terrain


def test_terrain_mesh_is_exactly_the_grid() -> None:
    t = generate_terrain((0.0, 0.0, 40.0, 30.0), 2.0, seed=3)
    h, w = t.shape
    mesh = t.to_mesh()
    assert len(mesh.faces) == 2 * (h - 1) * (w - 1)
    assert np.array_equal(mesh.vertices[:, 2], t.heights_hw.ravel())
    assert np.all(mesh.face_normals[:, 2] > 0), "ground normals must point up"
    grid_xy = mesh.vertices[:, :2]
    assert np.allclose(t.height(grid_xy), t.heights_hw.ravel(), atol=1e-12)
    assert np.allclose(t.mesh_height(grid_xy), t.heights_hw.ravel(), atol=1e-12)


@given(st.floats(0.0, 40.0), st.floats(0.0, 30.0))
def test_mesh_height_lies_on_the_triangulation(x: float, y: float) -> None:
    t = generate_terrain((0.0, 0.0, 40.0, 30.0), 2.0, seed=3)
    tri = t.vertices_n3()[t.faces_f3()]
    z = t.mesh_height([[x, y]])[0]
    # barycentric coordinates of (x, y) in every face; the faces containing it give z
    a, b, c = tri[:, 0, :2], tri[:, 1, :2], tri[:, 2, :2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    l1 = ((x - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (y - a[:, 1])) / det
    l2 = ((b[:, 0] - a[:, 0]) * (y - a[:, 1]) - (x - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
    inside = (l1 >= -1e-12) & (l2 >= -1e-12) & (l1 + l2 <= 1 + 1e-12)
    assert inside.any()
    zs = (1 - l1 - l2) * tri[:, 0, 2] + l1 * tri[:, 1, 2] + l2 * tri[:, 2, 2]
    assert np.allclose(zs[inside], z, atol=1e-9)
    # bilinear and triangulated heights differ by at most |h_xy| cell^2 / 4
    hxy = np.abs(np.diff(np.diff(t.heights_hw, axis=0), axis=1)).max() / 4.0
    assert abs(t.height([[x, y]])[0] - z) <= hxy + 1e-12


def test_terrain_normals_are_unit_upward_and_match_gradient() -> None:
    t = generate_terrain((0.0, 0.0, 60.0, 60.0), 2.0, seed=1)
    xy = np.random.default_rng(0).uniform(5, 55, (200, 2))
    n = t.normal(xy)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0) and np.all(n[:, 2] > 0)
    eps = 1e-6
    dx = np.array([eps, 0.0])
    gx = (t.height(xy + dx) - t.height(xy - dx)) / (2 * eps)
    assert np.allclose(-n[:, 0] / n[:, 2], gx, atol=1e-5)


def test_terrain_matches_a_mujoco_height_field() -> None:
    """MuJoCo's hfield built from to_mujoco_hfield() is the same surface as to_mesh()."""
    t = generate_terrain((-20.0, -10.0, 20.0, 14.0), 2.0, seed=5)
    hf = t.to_mujoco_hfield()
    spec = mujoco.MjSpec()
    field = spec.add_hfield()
    field.name, field.nrow, field.ncol, field.size = "h", hf["nrow"], hf["ncol"], hf["size"]
    field.userdata = hf["data"].astype(np.float32).tolist()
    geom = spec.worldbody.add_geom()
    geom.type, geom.hfieldname, geom.pos = mujoco.mjtGeom.mjGEOM_HFIELD, "h", hf["pos"]
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    xy = np.random.default_rng(1).uniform([-19, -9], [19, 13], (100, 2))
    gid = np.zeros(1, np.int32)
    z = [50.0 - mujoco.mj_ray(model, data, np.array([x, y, 50.0]), np.array([1e-9, 1e-9, -1.0]),
                              None, 1, -1, gid) for x, y in xy]
    assert np.abs(np.array(z) - t.mesh_height(xy)).max() < 1e-4


def test_terrain_rejects_bad_grids() -> None:
    with pytest.raises(ValueError):
        Terrain(np.zeros((1, 5)), (0.0, 0.0), 1.0)
    with pytest.raises(ValueError):
        Terrain(np.zeros((3, 3)), (0.0, 0.0), 0.0)


# ----------------------------------------------------------------------------- roads


def test_road_network_interface(city: City) -> None:
    roads = city.roads
    assert roads.nodes_k2.dtype == np.float64 and roads.nodes_k2.shape[1] == 2
    kinds = Counter(e.kind for e in roads.edges)
    assert set(kinds) == {"grid", "curved"}
    for i, e in enumerate(roads.edges):
        assert np.array_equal(e.centerline_p2[0], roads.nodes_k2[e.a])
        assert np.array_equal(e.centerline_p2[-1], roads.nodes_k2[e.b])
        assert e.centerline_p2.dtype == np.float64 and e.width > 0
        assert (i, e.b) in roads.neighbours(e.a) and (i, e.a) in roads.neighbours(e.b)
    seen, todo = {0}, [0]  # connected
    while todo:
        for _, nb in roads.neighbours(todo.pop()):
            if nb not in seen:
                seen.add(nb)
                todo.append(nb)
    assert len(seen) == len(roads.nodes_k2)
    assert max(roads.degree(k) for k in range(len(roads.nodes_k2))) >= 4  # junctions


def test_road_distance_is_exact() -> None:
    roads = generate_roads(RoadParams(4, 4, 50.0, bend_fraction=0.3, diagonal_fraction=0.2),
                           np.random.default_rng(2))
    xy = np.random.default_rng(3).uniform(-10, 210, (500, 2))
    a, b, half, ids = roads.segments()
    ab = b - a
    t = np.clip(((xy[:, None] - a) * ab).sum(-1) / (ab**2).sum(-1), 0, 1)
    d = np.linalg.norm(xy[:, None] - (a + t[..., None] * ab), axis=-1)
    dist, _ = roads.distance(xy)
    assert np.allclose(dist, d.min(1), atol=1e-9)
    assert np.allclose(roads.clearance(xy), (d - half).min(1), atol=1e-9)
    d_ex = np.where(ids == 5, np.inf, d)
    assert np.allclose(roads.distance(xy, exclude_edge=5)[0], d_ex.min(1), atol=1e-9)


# ----------------------------------------------------------------------------- the city


def test_city_is_deterministic(city: City) -> None:
    again = generate_city(preset("tiny"), 0)
    assert digests(again.objects) == digests(city.objects)
    assert again.scene().digest() == city.scene().digest()
    other = generate_city(preset("tiny"), 1)
    assert other.scene().digest() != city.scene().digest()


def test_components_have_their_own_seeds(city: City) -> None:
    fewer_cars = generate_city(preset("tiny", car_density=0.1), 0)
    keep = (Semantic.BUILDING, Semantic.VEGETATION, Semantic.ROAD, Semantic.POLE)
    assert digests(fewer_cars.objects_of(*keep)) == digests(city.objects_of(*keep))
    assert len(fewer_cars.objects_of(Semantic.CAR)) < len(city.objects_of(Semantic.CAR))


def test_tiny_city_content_and_size(city: City) -> None:
    sems = {o.semantic for o in city.objects}
    expected = {Semantic.GROUND, Semantic.ROAD, Semantic.SIDEWALK, Semantic.BUILDING,
                Semantic.VEGETATION, Semantic.TRUNK, Semantic.POLE, Semantic.SIGN, Semantic.CAR,
                Semantic.WALL, Semantic.FENCE}
    assert expected <= sems, f"missing classes {expected - sems}"
    assert city.n_triangles < 100_000
    assert {lot.kind for lot in city.lots} == {"buildings", "park", "square"}
    footprints = {o.attrs.get("footprint") for o in city.objects_of(Semantic.BUILDING)}
    assert {"rect", "L"} <= footprints
    for o in city.objects:
        assert 0.0 <= o.reflectivity <= 1.0
        assert len(o.mesh.faces) > 0, o.name
        if o.semantic == Semantic.VEGETATION:
            assert not o.static
        if o.semantic == Semantic.CAR:
            assert o.movable and not o.static


def test_objects_stand_on_the_terrain(city: City) -> None:
    for o in city.objects:
        if o.semantic in (Semantic.GROUND, Semantic.ROAD):
            continue
        v = np.asarray(o.mesh.vertices)
        low = v[np.argsort(v[:, 2])[:8]]
        ground = city.terrain.mesh_height(low[:, :2])
        if o.semantic == Semantic.SIGN or o.attrs.get("kind") in ("tree", "glass"):
            continue  # plates, crowns and window bands hang above the ground by design
        # touches or enters the ground, and is not buried deeper than its foundations
        assert low[0, 2] <= ground.max() + 1e-6, o.name
        assert low[0, 2] >= ground.min() - ob.SINK - 0.6, o.name


def test_scene_arrays_follow_the_objects(city: City) -> None:
    scene = city.scene()
    assert scene.n_triangles == city.n_triangles
    assert scene.vertices_v3.dtype == np.float64 and scene.faces_f3.dtype == np.int64
    for k in np.random.default_rng(0).choice(scene.n_objects, 30, replace=False):
        obj = city.objects[k]
        sl = scene.object_faces(int(k))
        assert np.all(scene.object_id_f[sl] == k)
        assert np.all(scene.semantic_f[sl] == int(obj.semantic))
        assert np.all(scene.reflectivity_f[sl] == obj.reflectivity)
        tri = scene.vertices_v3[scene.faces_f3[sl]]
        assert np.allclose(tri.reshape(-1, 3), obj.mesh.vertices[obj.mesh.faces].reshape(-1, 3))
    assert np.allclose(np.linalg.norm(scene.normals_f3, axis=1), 1.0)
    assert isinstance(Scene.from_objects([]), Scene)


def test_blocks_repeat_for_ambiguity(city: City) -> None:
    """Some buildings are copies of others, moved and turned (repeated facades / blocks)."""
    shapes = Counter()
    for o in city.objects_of(Semantic.BUILDING):
        v = np.asarray(o.mesh.vertices)
        c = v.mean(axis=0)
        r_xy = np.linalg.norm(v[:, :2] - c[:2], axis=1)  # invariant to yaw and translation
        sig = np.round(np.column_stack([r_xy, v[:, 2] - v[:, 2].min()]), 5)
        shapes[sig[np.lexsort(sig.T)].tobytes()] += 1
    assert max(shapes.values()) >= 2


def test_presets_and_validation() -> None:
    assert set(PRESETS) == {"tiny", "small", "paper"}
    assert PRESETS["paper"].size_xy == (1500.0, 1500.0)
    with pytest.raises(ConfigError):
        preset("huge")
    with pytest.raises(ConfigError):
        preset("tiny", car_density=1.5)


@pytest.mark.slow
def test_small_preset_triangle_budget() -> None:
    small = generate_city(preset("small"), 0)
    assert 100_000 < small.n_triangles < 1_000_000


# ----------------------------------------------------------------------------- seasons


@pytest.fixture(scope="module")
def seasons(city: City) -> list[City]:
    return [make_season(city, s, seed=11) for s in range(4)]


def test_season_zero_is_the_city(city: City, seasons: list[City]) -> None:
    assert seasons[0] is city


def test_seasons_move_cars_and_change_vegetation(city: City, seasons: list[City]) -> None:
    base_cars = {tuple(np.round(o.attrs["xy"], 3)) for o in city.objects_of(Semantic.CAR)}
    base_veg = set(digests(city.objects_of(Semantic.VEGETATION)).values())
    for s in seasons[1:]:
        cars = {tuple(np.round(o.attrs["xy"], 3)) for o in s.objects_of(Semantic.CAR)}
        assert len(base_cars - cars) >= 0.3 * len(base_cars), "cars removed or moved"
        assert len(cars - base_cars) >= 0.1 * len(base_cars), "cars added or moved"
        veg = set(digests(s.objects_of(Semantic.VEGETATION)).values())
        assert len(veg - base_veg) >= 0.8 * len(base_veg)
    winter = seasons[2]
    bare = [o for o in winter.objects if o.attrs.get("kind") == "tree" and not o.attrs["leaves"]]
    assert len(bare) >= 0.5 * len([o for o in winter.objects if o.attrs.get("kind") == "tree"])
    shrubs_new = [o for o in seasons[1].objects if o.name.startswith("shrub_new")]
    assert shrubs_new


def test_construction_site_appears_later(city: City, seasons: list[City]) -> None:
    lot = construction_lot(city)
    assert lot is not None and lot.kind in ("square", "park")
    for s in seasons:
        site = s.objects_of(Semantic.CONSTRUCTION)
        if s.season < CONSTRUCTION_SEASON:
            assert not site
        else:
            kinds = Counter(o.attrs["kind"] for o in site)
            assert kinds["crane"] == 1 and kinds["container"] >= 3
            assert any(o.name.startswith("site_fence") for o in s.objects_of(Semantic.FENCE))
            top = max(o.mesh.bounds[1, 2] for o in site)
            assert top > city.terrain.mesh_height([lot.centre])[0] + 20  # the crane stands
    assert digests(seasons[2].objects_of(Semantic.CONSTRUCTION)) == digests(
        seasons[3].objects_of(Semantic.CONSTRUCTION))


def test_static_structure_is_unchanged(city: City, seasons: list[City]) -> None:
    static = digests([o for o in city.objects if o.static])
    buildings = digests(city.objects_of(Semantic.BUILDING))
    for s in seasons[1:]:
        now = digests(s.objects)
        assert {k: now.get(k) for k in buildings} == buildings
        # the square keeps its static objects; nothing static disappears
        assert {k: now.get(k) for k in static} == static


def test_seasons_are_deterministic(city: City, seasons: list[City]) -> None:
    again = make_season(city, 2, seed=11)
    assert again.scene().digest() == seasons[2].scene().digest()
    assert make_season(city, 2, seed=12).scene().digest() != seasons[2].scene().digest()
