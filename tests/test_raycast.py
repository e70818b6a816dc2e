"""Ray-casting backends: agreement, exactness on the mesh, misses, axis-aligned rays."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from leader.errors import GeometryError
from synth.sensor.model import SensorModel
from synth.sensor.raycast import BACKENDS, RayHits, make_backend
from synth.world.city import City, generate_city, preset
from synth.world.scene import CityObject, Scene, Semantic


@pytest.fixture(scope="module")
def city() -> City:
    return generate_city(preset("tiny"), 0)


@pytest.fixture(scope="module")
def scene(city: City) -> Scene:
    return city.scene()


@pytest.fixture(scope="module")
def backends(scene: Scene) -> dict:
    return {name: make_backend(name, scene) for name in BACKENDS}


def lidar_rays(city: City, n_origins: int = 4, column_step: int = 6) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """HDL-32E ray fans (every ``column_step``-th column) from points along the roads, plus
    rays exactly along the axes."""
    model = SensorModel("hdl32e")
    dirs = model.dirs_local_cl3[::column_step].reshape(-1, 3)
    axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, -1.0]])
    o_all, d_all = [], []
    for k in range(n_origins):
        e = city.roads.edges[(7 * k) % len(city.roads.edges)]
        xy = e.centerline_p2[0] + 0.37 * (e.centerline_p2[-1] - e.centerline_p2[0])
        o = np.array([*xy, city.terrain.mesh_height(xy[None])[0] + 1.8])
        for d in (dirs, axes):
            o_all.append(np.broadcast_to(o, d.shape))
            d_all.append(d)
    return np.vstack(o_all), np.vstack(d_all)


def test_registry_and_errors(scene: Scene) -> None:
    assert set(BACKENDS) == {"open3d", "trimesh", "mujoco"}
    with pytest.raises(GeometryError):
        make_backend("optix", scene)
    b = make_backend("open3d", scene)
    with pytest.raises(GeometryError):
        b.cast(np.zeros(3), np.zeros((4, 3)))
    with pytest.raises(GeometryError, match="G dividing N"):
        b.cast(np.zeros((3, 3)), np.ones((4, 3)))
    with pytest.raises(GeometryError):
        b.cast(np.zeros((2, 2)), np.ones((4, 3)))


def test_group_origins_equal_per_ray_origins(city: City, backends: dict) -> None:
    """One origin per group of consecutive rays casts like the origin repeated per ray."""
    o, d = lidar_rays(city, n_origins=3)
    n_groups = 3
    d = d[: len(d) // n_groups * n_groups]
    o_g3 = o[:: len(d) // n_groups][:n_groups] + np.array([0.0, 0.0, 0.3])
    o_n3 = np.repeat(o_g3, len(d) // n_groups, axis=0)
    for name, b in backends.items():
        grouped, per_ray = b.cast(o_g3, d, 100.0), b.cast(o_n3, d, 100.0)
        assert grouped.hit_n.sum() > 0.5 * len(d), name
        assert np.array_equal(grouped.tri_id_n, per_ray.tri_id_n), name
        both = grouped.hit_n  # the float64 refinement sums in another order: ulps apart
        assert np.allclose(grouped.range_n[both], per_ray.range_n[both], rtol=0, atol=1e-9), name


@pytest.mark.parametrize("refine", [False, True])
def test_backends_agree(city: City, scene: Scene, refine: bool) -> None:
    """Same rays, three engines: ranges agree to < 1e-4 m (median), same misses and triangles."""
    o, d = lidar_rays(city)
    hits = {}
    for name in BACKENDS:
        b = make_backend(name, scene, refine=refine)
        hits[name] = b.cast(o, d, 100.0)
    ref = hits["open3d"]
    report = []
    for name in ("trimesh", "mujoco"):
        h = hits[name]
        both = ref.hit_n & h.hit_n
        diff = np.abs(ref.range_n[both] - h.range_n[both])
        miss_agree = float(np.mean(ref.hit_n == h.hit_n))
        tri_agree = float(np.mean(ref.tri_id_n[both] == h.tri_id_n[both]))
        report.append(f"{name} vs open3d (refine={refine}): median {np.median(diff):.2e} m, "
                      f"max {diff.max():.2e} m, miss agreement {miss_agree:.5f}, "
                      f"triangle agreement {tri_agree:.5f}, {len(o)} rays")
        assert np.median(diff) < 1e-4
        assert np.quantile(diff, 0.999) < 1e-3
        assert miss_agree > 0.999
        assert tri_agree > 0.99
    print("\n" + "\n".join(report))


def test_hits_lie_on_their_triangles(city: City, scene: Scene, backends: dict) -> None:
    o, d = lidar_rays(city, n_origins=2)
    for name, b in backends.items():
        h = b.cast(o, d, 100.0)
        idx = np.flatnonzero(h.hit_n)
        p = o[idx] + h.range_n[idx, None] * d[idx] / np.linalg.norm(d[idx], axis=1)[:, None]
        tri = scene.vertices_v3[scene.faces_f3[h.tri_id_n[idx]]]
        n = scene.normals_f3[h.tri_id_n[idx]]
        plane = np.abs(np.einsum("ij,ij->i", n, p - tri[:, 0]))
        assert plane.max() < 1e-4, name
        # inside the triangle (in-plane edge tests), up to 1e-4 m
        outside = np.zeros(len(p))
        for i in range(3):
            en = np.cross(tri[:, (i + 1) % 3] - tri[:, i], n)
            en /= np.linalg.norm(en, axis=1, keepdims=True)
            outside = np.maximum(outside, np.einsum("ij,ij->i", en, p - tri[:, i]))
        assert outside.max() < 1e-4, name
        assert np.allclose(h.normal_n3[idx], n)
        assert np.allclose(h.cos_n[idx], np.einsum("ij,ij->i", n, d[idx]))


def test_misses_and_max_range(backends: dict) -> None:
    up = np.array([[0.0, 0.0, 1.0], [0.3, 0.1, 1.0]])
    for name, b in backends.items():
        h = b.cast(np.array([0.0, 0.0, 200.0]), up, 1000.0)
        assert np.all(np.isinf(h.range_n)) and np.all(h.tri_id_n == -1), name
        assert np.all(h.normal_n3 == 0)
        down = np.array([[0.0, 0.0, -1.0]])
        far = b.cast(np.array([0.0, 0.0, 200.0]), down, 50.0)
        near = b.cast(np.array([0.0, 0.0, 200.0]), down, 1000.0)
        assert np.isinf(far.range_n[0]) and np.isfinite(near.range_n[0]), name


def _box_scene(offset: np.ndarray) -> Scene:
    box = trimesh.creation.box(extents=[4.0, 6.0, 2.0])
    box.apply_translation(offset)
    ground = trimesh.Trimesh([[-50, -50, -1], [50, -50, -1], [50, 50, -1], [-50, 50, -1]],
                             [[0, 1, 2], [0, 2, 3]], process=False)
    ground.apply_translation(offset)
    return Scene.from_objects([CityObject("box", Semantic.BUILDING, 0.5, box),
                               CityObject("ground", Semantic.GROUND, 0.2, ground)])


def _slab_range(o: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t1, t2 = (lo - o) / u, (hi - o) / u
    tmin = np.nanmax(np.minimum(t1, t2))
    tmax = np.nanmin(np.maximum(t1, t2))
    return float(tmin) if tmax >= tmin > 0 else np.inf


@settings(max_examples=15, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-0.15, 0.08), st.sampled_from([0.0, 3.0e3]))
def test_ranges_are_exact_on_a_box(yaw: float, pitch: float, far: float) -> None:
    """Against an analytic slab intersection, also far from the origin (float32 engines)."""
    offset = np.array([far, -far, 10.0])
    scene = _box_scene(offset)
    o = offset + np.array([-10.0 * np.cos(yaw), -10.0 * np.sin(yaw), 0.3])
    u = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    half = np.array([2.0, 3.0, 1.0])
    expected = _slab_range(o, u, offset - half, offset + half)
    assert np.isfinite(expected)  # the ray is aimed at the box
    for name in BACKENDS:
        h = make_backend(name, scene).cast(o, u[None], 1e3)
        assert abs(h.range_n[0] - expected) < 1e-6, name
        assert scene.object_names[scene.object_id_f[h.tri_id_n[0]]] == "box"


def test_axis_aligned_rays_hit(scene: Scene, backends: dict) -> None:
    """Rays exactly along the axes (the MuJoCo 4.0.1 miss case) hit like the others."""
    o = np.array([[-50.0, -25.0, 3.0]] * 4 + [[12.0, 20.0, 60.0]])
    d = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, -1.0]])
    results: dict[str, RayHits] = {n: b.cast(o, d, 500.0) for n, b in backends.items()}
    ref = results["open3d"]
    assert ref.hit_n[-1]
    for name, h in results.items():
        assert np.array_equal(h.hit_n, ref.hit_n), name
        assert np.allclose(h.range_n[ref.hit_n], ref.range_n[ref.hit_n], atol=1e-6), name


def test_mujoco_rays_see_the_mesh_not_its_convex_hull() -> None:
    """A U-shaped mesh geom: a ray into the notch passes, as the triangles say."""
    a = trimesh.creation.box(extents=[1, 3, 1])
    a.apply_translation([-1.0, 0, 0])
    b = trimesh.creation.box(extents=[1, 3, 1])
    b.apply_translation([1.0, 0, 0])
    scene = Scene.from_objects([CityObject("u", Semantic.WALL, 0.3,
                                           trimesh.util.concatenate([a, b]))])
    h = make_backend("mujoco", scene).cast(np.array([[0.0, 0.2, 5.0], [1.0, 0.2, 5.0]]),
                                           np.array([[0, 0.0, -1], [0, 0.0, -1]]))
    assert h.tri_id_n[0] == -1 and abs(h.range_n[1] - 4.5) < 1e-9
