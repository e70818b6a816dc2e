"""Real-time factor of the MuJoCo platform simulation, and how the platforms move.

Drives each platform preset along a covering tour of a city's road network for a fixed span of
simulated time (recording body poses at 100 Hz) and reports wall time, the real-time factor
(simulated seconds per wall second), path tracking and the attitude statistics that matter for
LiDAR relocalization: roll/pitch spread and the 5 Hz frame-to-frame steps (NCLT's body poses:
roll/pitch std ~1.6/3.1 deg, 5 Hz steps ~0.8/1.1 deg; Oxford's: steps ~0.07/0.08 deg). Each
preset also runs at the other candidate timestep, side by side in the same run.

    python benchmarks/bench_platform.py [--preset small] [--sim-s 600]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from leader.geometry.se3 import matrix_to_euler
from synth.motion.platform import platform_preset, simulate
from synth.motion.routes import LaneSpec, PathParams, covering_tour, route_to_path
from synth.world.city import preset
from synth.world.roads import generate_roads
from synth.world.terrain import generate_terrain


def run(name: str, timestep: float, sim_s: float, city_preset: str) -> dict:
    cp = preset(city_preset)
    roads = generate_roads(cp.road_params(), np.random.default_rng(0))
    hx, hy = cp.size_xy[0] / 2 + 40, cp.size_xy[1] / 2 + 40
    terrain = generate_terrain((-hx, -hy, hx, hy), cp.terrain_cell, seed=1,
                               bump_amplitude=cp.bump_amplitude)
    plat = platform_preset(name, timestep_s=timestep)
    route = covering_tour(roads, np.random.default_rng(1), max_turn_deg=plat.max_turn_deg)
    path = route_to_path(roads, route, PathParams(LaneSpec(plat.lane_mode),
                                                  plat.corner_radius_m, plat.uturn_radius_m))
    t = time.perf_counter()
    res = simulate(path, terrain, plat, seed=0, record_hz=100, duration_s=sim_s)
    wall = time.perf_counter() - t
    traj = res.trajectory
    ang = np.degrees([matrix_to_euler(T[:3, :3])[:2] for T in traj.resample(5.0).poses_n44])
    lat = path.lateral_error(traj.positions_n3[:, :2])
    return {"platform": name, "dt_ms": timestep * 1e3, "sim_s": res.sim_s, "wall_s": wall,
            "rtf": res.sim_s / wall, "km": float(res.s_m[-1]) / 1e3,
            "lat_p95": float(np.percentile(lat, 95)), "lat_max": float(lat.max()),
            "std": ang.std(axis=0), "step": np.diff(ang, axis=0).std(axis=0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="small", help="city preset for roads and terrain")
    ap.add_argument("--sim-s", type=float, default=600.0, help="simulated seconds per run")
    args = ap.parse_args()
    rows = [run(name, dt, args.sim_s, args.preset)
            for name in ("segway", "car") for dt in (0.005, 0.002)]
    print(f"city {args.preset}, {args.sim_s:.0f} s simulated per run, poses at 100 Hz")
    print(f"{'platform':<8} {'dt ms':>5} {'wall s':>7} {'RTF':>6} {'km':>5} {'lat p95':>7} "
          f"{'lat max':>7} {'roll/pitch std':>14} {'5 Hz steps':>11}")
    for r in rows:
        print(f"{r['platform']:<8} {r['dt_ms']:>5.0f} {r['wall_s']:>7.1f} {r['rtf']:>6.0f} "
              f"{r['km']:>5.2f} {r['lat_p95']:>7.2f} {r['lat_max']:>7.2f} "
              f"{r['std'][0]:>6.2f}/{r['std'][1]:<6.2f} {r['step'][0]:>5.2f}/{r['step'][1]:<5.2f}")
    for name in ("segway", "car"):
        a, b = (r for r in rows if r["platform"] == name)
        print(f"{name}: 5 ms step is {a['rtf'] / b['rtf']:.1f}x faster than 2 ms; 20 min of "
              f"driving takes ~{1200 / a['rtf']:.0f} s wall")


if __name__ == "__main__":
    main()
