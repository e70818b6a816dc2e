"""The dataset generator: preset -> city -> runs -> physics drives -> scans -> dataset files.

Pipeline (:func:`generate`):

1. the city of the preset and seed (``synth.world.city``), the sequences
   (``synth.output.sequences``):
   runs planned on the road graph (or a real ground-truth track replayed), driven by the
   MuJoCo platform, body poses recorded at ~100 Hz, frames every 1 / frame_rate_hz;
2. per sequence its season of the city (``synth.world.seasons``) and a ray caster on it;
3. per frame and sensor: the sensor pose along the trajectory for every column (motion
   distortion: each column at its own time, interpolated between ``SensorParams.pose_knots``
   poses per revolution, which the presets put on the 10 ms trajectory samples) -> ray cast
   -> range noise, drop, intensity (``synth.sensor.model``); returns whose measured range leaves
   (min_range + 1 mm, max_range) are dropped so every format can store them;
4. the writers of the chosen formats (``synth.output.writers``).

Conventions. A frame's timestamp ``t`` (int microseconds) is the firing time of its first
column (``SensorParams.reference = "start"``); the ground truth written for it is the EXACT
float64 pose of the sensor at ``t`` (bit-identical to the pose the scan was simulated with):
for the NCLT layout the pose of the sensor frame (body = sensor), for the Oxford layout the pose
of the left lidar frame in the NED world (``synth.motion.mounts``).

Determinism, shards and resume. Frame ``k`` of sequence ``s`` draws its noise from
``default_rng([seed, crc32(s), k, sensor index])``: its files depend on nothing else, so
``--shard i/n`` (the frames with ``k % n == i`` of every sequence) and reruns produce the same
bytes, and a rerun skips frames whose files all exist (atomic writes: existing = complete).
Sequence- and dataset-level files (trajectory cache, ground truth, splits, stats, extrinsics,
``generation.json``) are deterministic from the plan and written by EVERY shard (identical
bytes; existing ones are kept), so each shard's output is a readable dataset and the union of
all shards is the complete one. Packet streams (``velodyne_hits.bin``, pcap) are written per
frame as pieces and assembled by whichever shard finds every piece there
(:mod:`synth.output.streams`). ``generation.json`` records the resolved configuration; a root
generated with another configuration is refused. On a cluster: one ``plan_only`` run drives the
runs and caches the trajectories, then the job array runs ``--shard i/n`` (each shard alone
would also drive them, identically, on identical machines).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import platform as _platform
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from leader.errors import ConfigError
from leader.io import WriteBehind, atomic_write_text
from synth.motion.mounts import compose
from synth.motion.trajectory import Trajectory
from synth.output.presets import (
    ANY_LAYOUT_FORMATS,
    FORMATS,
    DatasetPreset,
    SensorMount,
    dataset_preset,
)
from synth.output.preview import write_previews
from synth.output.sequences import SequencePlan, TrajectorySource, plan_sequences
from synth.output.writers import DatasetWriter, FrameScans, WriterContext, make_writers
from synth.sensor.model import Scan, SensorModel
from synth.sensor.raycast import RaycastBackend, available_threads, make_backend
from synth.world.city import City, generate_city
from synth.world.city import preset as city_preset
from synth.world.seasons import make_season

F64 = NDArray[np.float64]
CONFIG_FILE = "generation.json"
CONFIG_VERSION = 2  # 2: firing-time azimuths, velodyne_hits.bin, pcap


@dataclass(frozen=True)
class GenerationConfig:
    """What defines the files of a generated dataset (shards and workers do not)."""

    preset: DatasetPreset
    seed: int = 0
    formats: tuple[str, ...] = ()  # () = the preset's layout
    max_frames: int | None = None  # per sequence; None = the preset's cap
    distortion: bool = True  # False: every column at the frame's reference pose
    backend: str = "open3d"
    trajectory: TrajectorySource | None = None
    overrides: dict = field(default_factory=dict)  # as given by the user (recorded only)

    @property
    def resolved_formats(self) -> tuple[str, ...]:
        return self.formats or (self.preset.layout,)

    @property
    def frame_cap(self) -> int | None:
        return self.max_frames if self.max_frames is not None else self.preset.max_frames

    def to_json(self) -> dict:
        """The resolved configuration, JSON-ready, with the versions that produced it."""
        return {
            "generator": "synth.generate", "config_version": CONFIG_VERSION,
            "preset": self.preset.name, "seed": self.seed,
            "formats": list(self.resolved_formats), "max_frames": self.frame_cap,
            "distortion": self.distortion, "backend": self.backend,
            "trajectory": None if self.trajectory is None else {
                **dataclasses.asdict(self.trajectory), "sha256": self.trajectory.digest()},
            "overrides": self.overrides, "resolved_preset": _jsonable(self.preset),
            "versions": _versions(),
        }


def _jsonable(obj: object) -> object:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    return obj


def _versions() -> dict[str, str]:
    out = {"python": _platform.python_version()}
    for dist in ("leader", "numpy", "scipy", "open3d", "trimesh", "mujoco", "h5py"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[dist] = metadata.version(dist)
    return out


def make_config(preset: str | DatasetPreset, seed: int = 0, **options: object) -> GenerationConfig:
    """A configuration from a preset name (or preset) and the CLI-level options."""
    p = dataset_preset(preset) if isinstance(preset, str) else preset
    given = {k: v for k, v in options.items() if v is not None}
    if "trajectory" in given:
        given["trajectory"] = _trajectory_source(given["trajectory"])
    overrides = {k: (str(v) if isinstance(v, Path) else _jsonable(v)) for k, v in given.items()}
    cfg = GenerationConfig(p, seed, overrides=overrides, **given)  # type: ignore[arg-type]
    allowed = (p.layout, *ANY_LAYOUT_FORMATS)
    bad = [f for f in cfg.resolved_formats if f not in allowed]
    if bad:
        raise ConfigError(f"format: preset {p.name} (the {p.layout} layout) writes "
                          f"{list(allowed)}, got {bad} (formats: {list(FORMATS)})")
    return cfg


def _trajectory_source(value: object) -> TrajectorySource:
    if isinstance(value, TrajectorySource):
        return value
    path = Path(str(value))
    if not path.is_file():
        raise ConfigError(f"trajectory: {path}: file not found")
    return TrajectorySource(str(path))


# ----------------------------------------------------------------------------- shards
def parse_shard(text: str | None) -> tuple[int, int]:
    """"i/n" -> (i, n) with 0 <= i < n; None -> (0, 1)."""
    if text is None:
        return 0, 1
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ConfigError(f"shard: expected 'i/n' (e.g. 0/4), got {text!r}") from None
    if not 0 <= i < n:
        raise ConfigError(f"shard: expected 0 <= i < n, got {text!r}")
    return i, n


def shard_frames(n_frames: int, shard: tuple[int, int]) -> range:
    """Frame indices of a shard: every n-th frame from the i-th."""
    return range(shard[0], n_frames, shard[1])


def frame_rng(seed: int, sequence: str, k: int, sensor: int) -> np.random.Generator:
    """The generator of frame ``k``'s sensor ``sensor``: independent of shards and reruns."""
    return np.random.default_rng([seed, zlib.crc32(sequence.encode()), k, sensor])


# ----------------------------------------------------------------------------- one frame
class KnotPoses:
    """``t -> T_world_S`` for one frame, t in seconds after its timestamp.

    The knot times the sensor model asks for are evaluated in one vectorised trajectory call
    (other times fall back to single calls); the poses are those of
    ``SequencePlan.sensor_poses`` at the same integer microseconds.
    """

    def __init__(self, traj: Trajectory, T_bs_44: F64, t_us: int, knot_t_s: F64) -> None:
        self.traj, self.T_bs, self.t_us = traj, T_bs_44, t_us
        times = t_us + np.round(knot_t_s * 1e6).astype(np.int64)
        self.knots = compose(traj.pose_at(times), T_bs_44)
        self.index = {float(t): k for k, t in enumerate(knot_t_s)}

    def __call__(self, t_s: float) -> F64:
        k = self.index.get(float(t_s))
        if k is not None:
            return self.knots[k]
        return compose(self.traj.pose_at(self.t_us + round(t_s * 1e6)), self.T_bs)


def _knot_times(model: SensorModel) -> F64:
    n = model.params.pose_knots
    return np.linspace(0.0, model.period, n) if n else model.column_time_c


def keep_storable(scan: Scan, model: SensorModel) -> Scan:
    """Drop returns whose measured range leaves (min_range + 1 mm, max_range)."""
    r = scan.range_n
    ok = (r > model.min_range + 1e-3) & (r < model.max_range)
    if ok.all():
        return scan
    idx = np.flatnonzero(ok)
    per_point = {f.name: getattr(scan, f.name)[idx] for f in dataclasses.fields(scan)
                 if f.name.endswith("_n") or f.name.endswith("_n3")}
    return dataclasses.replace(scan, **per_point)


def simulate_frame(cfg: GenerationConfig, seq: SequencePlan, k: int, backend: RaycastBackend,
                   model: SensorModel) -> FrameScans:
    """The scans of frame ``k`` of ``seq`` for every mount (module docstring, step 3)."""
    t_us = int(seq.frame_times_us[k])
    scans = {}
    for j, mount in enumerate(cfg.preset.mounts):
        pose = frame_pose_source(cfg, seq, t_us, mount, model)
        scan = model.scan(backend, pose, 0.0, frame_rng(cfg.seed, seq.name, k, j))
        scans[mount.name] = keep_storable(scan, model)
    return FrameScans(seq, k, t_us, scans)


def frame_pose_source(cfg: GenerationConfig, seq: SequencePlan, t_us: int, mount: SensorMount,
                      model: SensorModel) -> KnotPoses | F64:
    T_bs = mount.T_body_sensor_44
    if cfg.distortion:
        return KnotPoses(seq.trajectory, T_bs, t_us, _knot_times(model))
    return compose(seq.trajectory.pose_at(t_us), T_bs)


# ----------------------------------------------------------------------------- the run
@dataclass
class World:
    """What every process of a generation builds first (deterministic)."""

    cfg: GenerationConfig
    city: City
    sequences: list[SequencePlan]
    model: SensorModel
    writers: list[DatasetWriter]


def build_world(cfg: GenerationConfig, root: Path, progress: bool = False) -> World:
    p = cfg.preset
    city = generate_city(city_preset(p.city, **p.city_overrides), cfg.seed)
    seqs = plan_sequences(city, p, cfg.seed, max_frames=cfg.frame_cap, source=cfg.trajectory,
                          root=root, progress=progress)
    model = SensorModel(p.beam(), p.sensor)
    ctx = WriterContext(root, p, p.load_spec(), model)
    return World(cfg, city, seqs, model, make_writers(cfg.resolved_formats, ctx))


def check_root(cfg: GenerationConfig, root: Path) -> None:
    """Write ``generation.json``, or refuse a root generated with another configuration."""
    path = Path(root) / CONFIG_FILE
    config = cfg.to_json()
    if path.is_file():
        old = json.loads(path.read_text(encoding="utf-8"))
        old.pop("overrides", None)
        new = json.loads(json.dumps({k: v for k, v in config.items() if k != "overrides"}))
        if old != new:
            diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise ConfigError(f"{path}: the dataset root holds a dataset generated with another "
                              f"configuration (differs in {diff}); use a new root")
        return
    atomic_write_text(path, json.dumps(config, indent=2, sort_keys=True) + "\n")


def write_sequence_files(world: World) -> None:
    """Ground truth per sequence, then splits, stats and extrinsics (every shard does)."""
    for seq in world.sequences:
        for w in world.writers:
            w.write_sequence(seq)
    for w in world.writers:
        w.write_dataset(world.sequences)


def _missing(world: World, seq: SequencePlan, k: int) -> bool:
    return not all(p.is_file() for w in world.writers for p in w.frame_files(seq, k))


def _season_backend(world: World, seq: SequencePlan, threads: int | None) -> RaycastBackend:
    p = world.cfg.preset
    scene = make_season(world.city, seq.season, world.cfg.seed, p.season).scene()
    opts = {"threads": threads} if world.cfg.backend == "open3d" and threads else {}
    return make_backend(world.cfg.backend, scene, **opts)


def write_frames(world: World, shard: tuple[int, int], threads: int | None = None,
                 progress: bool = True, position: int = 0) -> int:
    """Simulate and write the shard's missing frames; returns how many were written."""
    written = 0
    for seq in world.sequences:
        todo = [k for k in shard_frames(seq.n_frames, shard) if _missing(world, seq, k)]
        if not todo:
            continue
        backend = _season_backend(world, seq, threads)
        label = f"{seq.name}" + (f" [{shard[0]}/{shard[1]}]" if shard[1] > 1 else "")
        frames = tqdm(todo, desc=label, unit="frame", disable=not progress, position=position,
                      leave=position == 0)
        with WriteBehind() as behind:  # frame k is written while frame k + 1 is simulated
            for k in frames:
                frame = simulate_frame(world.cfg, seq, k, backend, world.model)
                for w in world.writers:
                    behind.submit(w.write_frame, frame)
                written += 1
    return written


def write_world_previews(world: World, root: Path) -> list[Path]:
    """The preview PNGs of ``world``, the scan one of frame 0 of the first sequence with frames."""
    seq = next((s for s in world.sequences if s.n_frames), None)
    frame = None if seq is None else simulate_frame(
        world.cfg, seq, 0, _season_backend(world, seq, None), world.model)
    title = f"{world.cfg.preset.name}, seed {world.cfg.seed}"
    return write_previews(root, world.city, world.sequences, title, world.model, frame)


@dataclass(frozen=True)
class GenerationReport:
    root: Path
    sequences: dict[str, int]  # frames per sequence (all shards)
    frames_written: int  # by this call


def generate(cfg: GenerationConfig, root: str | Path, *, shard: tuple[int, int] = (0, 1),
             workers: int = 1, preview: bool = False, plan_only: bool = False,
             progress: bool = True) -> GenerationReport:
    """Generate (or resume) the dataset of ``cfg`` in ``root`` (see the module docstring).

    ``workers`` > 1 splits this shard further into a local process pool (the trajectories are
    driven once, here, before the pool starts); ``plan_only`` writes everything but the frames.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    check_root(cfg, root)
    world = build_world(cfg, root, progress)
    write_sequence_files(world)
    if preview and shard[0] == 0:
        write_world_previews(world, root)
    frames = {s.name: s.n_frames for s in world.sequences}
    if plan_only:
        return GenerationReport(root, frames, 0)
    writers, sequences = world.writers, world.sequences
    if workers <= 1:
        n = write_frames(world, shard, progress=progress)
    else:
        del world  # the workers build their own
        n = _pool(cfg, root, shard, workers, progress)
    finish_sequences(writers, sequences)
    return GenerationReport(root, frames, n)


def finish_sequences(writers: list[DatasetWriter], sequences: list[SequencePlan]) -> None:
    """Sequence files made of every frame (packet streams), once all frames exist."""
    for seq in sequences:
        for w in writers:
            w.finish_sequence(seq)


def _worker(args: tuple[GenerationConfig, str, tuple[int, int], int, bool, int]) -> int:
    cfg, root, shard, threads, progress, position = args
    world = build_world(cfg, Path(root))
    return write_frames(world, shard, threads=threads, progress=progress, position=position)


@contextlib.contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """Children inherit OPENBLAS_NUM_THREADS=1 (numpy reads it at import): small products
    next to the ray caster's threads stay fast."""
    old = os.environ.get("OPENBLAS_NUM_THREADS")
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("OPENBLAS_NUM_THREADS", None)
        else:
            os.environ["OPENBLAS_NUM_THREADS"] = old


def _pool(cfg: GenerationConfig, root: Path, shard: tuple[int, int], workers: int,
          progress: bool) -> int:
    import multiprocessing as mp

    i, n = shard
    threads = max(available_threads() // workers, 1)
    jobs = [(cfg, str(root), (i + n * j, n * workers), threads, progress, j)
            for j in range(workers)]
    with _single_threaded_blas(), mp.get_context("spawn").Pool(workers) as pool:
        return sum(pool.map(_worker, jobs))
