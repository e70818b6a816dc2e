"""The sequences of a generated dataset: planned on the road graph (or replayed from a real
ground-truth file), driven by the physics platform, and cut into frames.

Everything here is deterministic in (preset, seed, options): every shard of a generation
computes the same sequences, and :func:`plan_sequences` caches the driven trajectories in the
dataset root (``trajectories/<sequence>.npz``) so that later shards and reruns load them
instead of driving again.

Frames: frame ``k`` of a sequence starts at ``t_k = t_start + k * 1e6 / frame_rate_hz`` us
(integers; on the 100 Hz trajectory samples for the presets' rates) and covers one sensor
revolution; ``t_k`` is the frame's timestamp and the time of its reference pose.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from leader.data.formats import ground_truth_h5, oxford
from leader.errors import ConfigError
from leader.geometry.se3 import invert
from synth.motion.mounts import VEHICLE_IN_BODY_XYZ, compose, translation
from synth.motion.platform import follow_trajectory, platform_preset, simulate
from synth.motion.runs import RunPlanParams, plan_runs, start_time_from_name
from synth.motion.trajectory import Trajectory, drape_on_terrain, from_ground_truth
from synth.output.npz import read_npz, write_npz
from synth.output.presets import DatasetPreset
from synth.world.city import City
from synth.world.roads import RoadNetwork, component_roots

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class TrajectorySource:
    """A real ground-truth h5 file (SGLoc layout) to drive instead of planned runs.

    Every sequence replays the window [start_s, start_s + duration_s] of it, moved into the
    city (the centre of its XY box onto the junction nearest to the city centre), timed from
    the sequence's start. ``frame``: "body" (NCLT-like FRD body poses in a NED-like world)
    or "velodyne_left" (Oxford lidar poses: converted to the vehicle with the published
    extrinsic first).
    ``mode``: "kinematic" (draped over the terrain, real attitude dynamics) or "physics" (the
    preset's platform follows the XY track).
    """

    path: str
    start_s: float = 0.0
    duration_s: float | None = None
    frame: str = "body"
    mode: str = "kinematic"

    def __post_init__(self) -> None:
        if self.frame not in ("body", "velodyne_left"):
            raise ConfigError(f"trajectory frame: expected 'body' or 'velodyne_left', got "
                              f"{self.frame!r}")
        if self.mode not in ("kinematic", "physics"):
            raise ConfigError(f"trajectory mode: expected 'kinematic' or 'physics', got "
                              f"{self.mode!r}")

    def digest(self) -> str:
        return hashlib.sha256(Path(self.path).read_bytes()).hexdigest()


@dataclass(frozen=True, eq=False)
class SequencePlan:
    """One sequence: name, split, visit index, body trajectory and frame timestamps."""

    name: str
    split: str  # "train" | "test"
    season: int
    trajectory: Trajectory  # T_world_body at the preset's record_hz (city frame)
    frame_times_us: I64

    @property
    def n_frames(self) -> int:
        return len(self.frame_times_us)

    def sensor_poses(self, T_body_sensor_44: F64) -> F64:
        """(F, 4, 4) sensor poses at the frame timestamps (exactly those of the scans)."""
        return compose(self.trajectory.pose_at(self.frame_times_us), T_body_sensor_44)

    def sensor_trajectory(self, T_body_sensor_44: F64) -> F64:
        """(M, 4, 4) sensor poses at every trajectory sample."""
        return compose(self.trajectory.poses_n44, T_body_sensor_44)


def revolution_us(preset: DatasetPreset) -> int:
    """Duration of one sensor revolution in whole microseconds."""
    rate = preset.sensor.rate_hz or preset.beam().rate_hz
    return int(np.ceil(1e6 / rate))


def frame_times(traj: Trajectory, preset: DatasetPreset, max_frames: int | None) -> I64:
    """Frame timestamps: every 1 / frame_rate_hz from the first sample, each followed by a
    whole revolution inside the trajectory, at most ``max_frames``."""
    period = round(1e6 / preset.frame_rate_hz)
    t0, t1 = int(traj.times_us[0]), int(traj.times_us[-1])
    n = max((t1 - revolution_us(preset) - t0) // period + 1, 0)
    if max_frames is not None:
        n = min(n, max_frames)
    return t0 + period * np.arange(n, dtype=np.int64)


def drive_duration_s(preset: DatasetPreset, max_frames: int | None) -> float | None:
    """Simulated time needed for ``max_frames`` frames (None: drive the whole route)."""
    if max_frames is None:
        return None
    period = 1e6 / preset.frame_rate_hz
    return (max(max_frames - 1, 0) * period + revolution_us(preset)) * 1e-6 + 0.5


# ----------------------------------------------------------------------------- planned runs
def road_district(roads: RoadNetwork, size_m: tuple[float, float] | None) -> RoadNetwork:
    """The roads lying inside a centred box (their largest connected part); all roads for
    None. Node indices are kept, so routes on the district are routes of the city."""
    if size_m is None:
        return roads
    half = np.asarray(size_m, dtype=np.float64) / 2 + 1e-6
    inside = [e for e in roads.edges if np.all(np.abs(e.centerline_p2) <= half)]
    if not inside:
        raise ConfigError(f"district {size_m} m: no road lies inside it")
    return RoadNetwork(roads.nodes_k2, _largest_component(inside, len(roads.nodes_k2)))


def _largest_component(edges: list, n_nodes: int) -> list:
    node_roots = component_roots(n_nodes, ((e.a, e.b) for e in edges))
    roots = [node_roots[e.a] for e in edges]
    best = max(set(roots), key=lambda r: (roots.count(r), -r))
    return [e for e, r in zip(edges, roots, strict=True) if r == best]


def run_params(preset: DatasetPreset) -> RunPlanParams:
    return RunPlanParams(preset.train, preset.test, platform=preset.platform,
                         season_indices=preset.season_indices(), **preset.runs)


def _driven(city: City, preset: DatasetPreset, seed: int, max_frames: int | None,
            progress: bool = False) -> list[tuple[str, str, int, Trajectory]]:
    net = road_district(city.roads, preset.district_m)
    plans = plan_runs(city, net, city.terrain, run_params(preset), seed)
    platform = platform_preset(preset.platform)
    out = []
    for p in plans:
        res = simulate(p.path, city.terrain, platform, seed=p.seed, record_hz=preset.record_hz,
                       duration_s=drive_duration_s(preset, max_frames),
                       start_time_us=p.start_time_us, progress=progress)
        out.append((p.name, p.split, p.season_index, res.trajectory))
    return out


# ----------------------------------------------------------------------------- real tracks
def real_window(city: City, preset: DatasetPreset, source: TrajectorySource,
                max_frames: int | None = None) -> Trajectory:
    """The body trajectory of the source's window, in the city, draped over its terrain."""
    ts, poses = ground_truth_h5.read_sgloc_h5(source.path)
    if source.frame == "velodyne_left":  # lidar -> Oxford vehicle frame (FRD)
        poses = compose(poses, invert(oxford.extrinsic_pose("velodyne_left")))
    duration, limit = source.duration_s, drive_duration_s(preset, max_frames)
    if limit is not None:
        duration = limit if duration is None else min(duration, limit)
    lo, hi = city.bounds[0, :2], city.bounds[1, :2]
    window = from_ground_truth(poses, ts, (lo[0], lo[1], hi[0], hi[1]), start_s=source.start_s,
                               duration_s=duration, frame="ned")
    # from the city centre (often inside a block) onto the junction nearest to it
    nodes = city.roads.nodes_k2
    shift = translation([*(nodes[np.argmin(np.linalg.norm(nodes - (lo + hi) / 2, axis=1))]
                           - (lo + hi) / 2), 0.0])
    window = drape_on_terrain(window.transformed(shift), city.terrain,
                              platform_preset(preset.platform).wheel_radius)
    if source.frame == "velodyne_left":  # the car body's origin: behind the vehicle origin
        axle = translation([-VEHICLE_IN_BODY_XYZ[0], -VEHICLE_IN_BODY_XYZ[1], 0.0])
        window = Trajectory(window.times_us, compose(window.poses_n44, axle))
    return window


def _replayed(city: City, preset: DatasetPreset, source: TrajectorySource,
              max_frames: int | None) -> list[tuple[str, str, int, Trajectory]]:
    base = real_window(city, preset, source, max_frames)
    platform = platform_preset(preset.platform)
    out = []
    for k, (name, split) in enumerate(_names(preset)):
        start = start_time_from_name(name, 0)
        traj = Trajectory(base.times_us - base.times_us[0] + start, base.poses_n44)
        if source.mode == "physics":
            traj = follow_trajectory(traj, city.terrain, platform, seed=k,
                                     record_hz=preset.record_hz, start_time_us=start)
        else:
            traj = traj.resample(preset.record_hz)
        out.append((name, split, preset.season_indices()[k], traj))
    return out


def _names(preset: DatasetPreset) -> list[tuple[str, str]]:
    return [(n, "train") for n in preset.train] + [(n, "test") for n in preset.test]


# ----------------------------------------------------------------------------- cache
def trajectory_path(root: Path, name: str) -> Path:
    return Path(root) / "trajectories" / f"{name}.npz"


def _save(root: Path, name: str, traj: Trajectory) -> None:
    write_npz(trajectory_path(root, name), {"times_us": traj.times_us, "poses": traj.poses_n44})


def _load(root: Path, name: str) -> Trajectory | None:
    path = trajectory_path(root, name)
    if not path.is_file():
        return None
    data = read_npz(path)
    return Trajectory(data["times_us"], data["poses"])


def plan_sequences(city: City, preset: DatasetPreset, seed: int, *,
                   max_frames: int | None = None, source: TrajectorySource | None = None,
                   root: Path | None = None, progress: bool = False) -> list[SequencePlan]:
    """The dataset's sequences (train first), driven or loaded from the cache in ``root``."""
    cached = [_load(root, n) for n, _ in _names(preset)] if root is not None else []
    if cached and all(t is not None for t in cached):
        seasons = preset.season_indices()
        runs = [(n, s, seasons[k], cached[k]) for k, (n, s) in enumerate(_names(preset))]
    else:
        runs = (_replayed(city, preset, source, max_frames) if source is not None
                else _driven(city, preset, seed, max_frames, progress))
        if root is not None:
            for name, _, _, traj in runs:
                _save(root, name, traj)
    return [SequencePlan(name, split, season, traj, frame_times(traj, preset, max_frames))
            for name, split, season, traj in runs]
