"""Dataset presets: city + seasons + platform + run design + sensors + frame rate + layout.

:data:`PRESETS` is the explicit registry. A preset's sequence names are those of its dataset
spec (``datasets/synthetic-nclt.toml``, ``datasets/synthetic-oxford.toml``), in the same split;
the tiny and small presets use some of them, and the split files written into the dataset root
list the ones that exist (``leader.data.sequence.split_frames`` prefers those files).

Seasons: a sequence's *visit index* (``synth.world.seasons.make_season``: 0 = the city itself, later
visits move cars, regrow or strip the trees and, from ``SeasonParams.construction_season`` on,
add a construction site) is its rank in the chronological order of all the spec's sequences,
so a sequence name means the same world in every preset.

=============  ======  =================  ========  =====  ==============================
preset         layout  city (district)    platform  runs   frames per run (seed 0)
=============  ======  =================  ========  =====  ==============================
nclt-tiny      nclt    tiny, whole        segway    2 + 1  1 Hz, 70-80
nclt-small     nclt    small, 2x2 blocks  segway    2 + 2  1 Hz, 280-510
nclt-paper     nclt    paper, 4x4 blocks  segway    4 + 4  5 Hz, ~13-16k (3.7-4.4 km)
oxford-tiny    oxford  tiny, whole        car       1 + 1  4 Hz, ~75
oxford-small   oxford  small, 2x2 blocks  car       2 + 2  5 Hz, 280-340
oxford-paper   oxford  paper, 4x4 blocks  car       4 + 4  20 Hz, ~10-12k (3.5-4.2 km)
=============  ======  =================  ========  =====  ==============================

The HDL-32E spins at 10 Hz (NCLT, 2170 columns) or 20 Hz (Oxford, 1125 columns of 0.32 deg,
so that every column azimuth is a whole number of the png's 0.01 deg units); a frame is one
revolution starting at its timestamp, frames are taken every 1 / frame_rate_hz. Tiny and small
presets thin the frames so that a few dozen / hundred frames span whole runs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from leader.data.formats import hdl32e
from leader.data.specs import DatasetSpec, load_spec
from leader.errors import ConfigError
from synth.motion.mounts import oxford_body_sensor
from synth.motion.platform import platform_preset
from synth.sensor.model import BeamTable, SensorParams
from synth.world.seasons import SeasonParams

F64 = NDArray[np.float64]

LAYOUTS = ("nclt", "oxford")
FORMATS = ("nclt", "oxford", "native", "pcap")
#: Formats every layout can add to its own.
ANY_LAYOUT_FORMATS = ("native", "pcap")


@dataclass(frozen=True)
class SensorMount:
    """A lidar on the platform: its name in the files and ``T_body_S`` (row-major 16 floats)."""

    name: str
    T_body_sensor: tuple[float, ...]

    @property
    def T_body_sensor_44(self) -> F64:  # noqa: N802 (the project's pose naming)
        return np.asarray(self.T_body_sensor, dtype=np.float64).reshape(4, 4)

    @classmethod
    def of(cls, name: str, T_44: F64) -> SensorMount:
        return cls(name, tuple(float(v) for v in np.asarray(T_44, dtype=np.float64).ravel()))


@dataclass(frozen=True)
class DatasetPreset:
    """Everything that defines a generated dataset except the seed (see module docstring)."""

    name: str
    description: str
    layout: str  # "nclt" | "oxford": the file layout, world frame and sensor conventions
    spec: str  # dataset spec whose sequence names and files this preset writes
    city: str  # synth.world.city preset
    platform: str  # synth.motion.platform preset
    train: tuple[str, ...]
    test: tuple[str, ...]
    mounts: tuple[SensorMount, ...]
    frame_rate_hz: float
    sensor: SensorParams
    city_overrides: dict = field(default_factory=dict)
    district_m: tuple[float, float] | None = None  # roads the runs cover (centred box)
    runs: dict = field(default_factory=dict)  # synth.motion.runs.RunPlanParams fields
    season: SeasonParams = field(default_factory=SeasonParams)
    beam_table: str = "hdl32e"
    record_hz: float = 100.0  # ground-truth trajectory rate
    max_frames: int | None = None  # per sequence

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ConfigError(f"preset {self.name}: layout: expected one of {LAYOUTS}, got "
                              f"{self.layout!r}")
        if not self.frame_rate_hz > 0 or (1e6 / self.frame_rate_hz) % 1:
            raise ConfigError(f"preset {self.name}: frame_rate_hz: expected a rate with a whole "
                              f"number of microseconds per frame, got {self.frame_rate_hz}")
        if not self.mounts:
            raise ConfigError(f"preset {self.name}: mounts: expected at least one sensor")

    @property
    def sequences(self) -> tuple[str, ...]:
        return self.train + self.test

    def load_spec(self) -> DatasetSpec:
        return load_spec(self.spec)

    def season_indices(self) -> tuple[int, ...]:
        """Visit index of every sequence (train then test): its rank among the spec's names."""
        spec = self.load_spec()
        order = sorted(spec.sequences)
        missing = [s for s in self.sequences if s not in order]
        if missing:
            raise ConfigError(f"preset {self.name}: sequences {missing} are not in spec "
                              f"{spec.source}")
        return tuple(order.index(s) for s in self.sequences)

    def beam(self) -> BeamTable:
        """The beam table with the exact HDL-32E elevations (-92 + 4 k) / 3 deg of the formats
        (the json table rounds them to 0.01 deg, 6 mm at 100 m)."""
        table = BeamTable.load(self.beam_table)
        if self.beam_table == "hdl32e":
            table = dataclasses.replace(table, elevation_deg_l=hdl32e.ELEVATIONS_DEG_BY_LASER_ID
                                        .astype(np.float64).copy())
        return table

    def replace(self, **changes: object) -> DatasetPreset:
        return dataclasses.replace(self, **changes)


# ----------------------------------------------------------------------------- the registry
NCLT_SPEC, OXFORD_SPEC = "synthetic-nclt", "synthetic-oxford"
_NCLT_NAMES = (("2030-01-15", "2030-04-15", "2030-05-15", "2030-06-15"),
               ("2030-07-15", "2030-10-15", "2030-11-15", "2030-12-15"))
_OXFORD_NAMES = tuple(tuple(f"{n}-10-00-00" for n in names) for names in _NCLT_NAMES)

_SEGWAY_MOUNT = (SensorMount.of("velodyne", platform_preset("segway").T_body_sensor_44),)
_CAR_MOUNTS = tuple(SensorMount.of(n, oxford_body_sensor(n))
                    for n in ("velodyne_left", "velodyne_right"))
# Pose knots every 10 ms, on the 100 Hz trajectory samples: the column poses are then exactly
# the trajectory's own interpolation (and the ground-truth CSV reproduces them).
# NCLT: HDL-32E at 10 Hz, 2170 columns, seam behind the platform.
_NCLT_SENSOR = SensorParams(pose_knots=11)
# Oxford: 20 Hz, 0.32 deg columns; the lidars look backwards (yaw ~ -pi): azimuth 0 is
# behind; the firing centre sits 0.090805 m above the sensor base (the SDK's point model).
_OXFORD_SENSOR = SensorParams(columns=1125, rate_hz=20.0, start_azimuth_deg=0.0, pose_knots=6,
                              beam_origin=(0.0, 0.0, hdl32e.BASE_TO_FIRE_HEIGHT_M))
# tiny: one short route and its reverse, on the centreline (not in opposite lanes), so the test
# run passes within ~1 m (its lateral shift and wander) of the training poses
_TINY_RUNS = {"max_length_m": 60.0, "n_detour_edges": 0, "reverse_fraction": 1.0,
              "lane_mode": "center"}


def _nclt(name: str, description: str, n: tuple[int, int], **kw: object) -> DatasetPreset:
    return DatasetPreset(name, description, "nclt", NCLT_SPEC, platform="segway",
                         train=_NCLT_NAMES[0][: n[0]], test=_NCLT_NAMES[1][: n[1]],
                         mounts=_SEGWAY_MOUNT, sensor=_NCLT_SENSOR, **kw)  # type: ignore[arg-type]


def _oxford(name: str, description: str, n: tuple[int, int], **kw: object) -> DatasetPreset:
    return DatasetPreset(name, description, "oxford", OXFORD_SPEC, platform="car",
                         train=_OXFORD_NAMES[0][: n[0]], test=_OXFORD_NAMES[1][: n[1]],
                         mounts=_CAR_MOUNTS, sensor=_OXFORD_SENSOR, **kw)  # type: ignore[arg-type]


PRESETS: dict[str, DatasetPreset] = {
    "nclt-tiny": _nclt("nclt-tiny", "CI: tiny city, one short route and its reverse",
                       (2, 1), city="tiny", frame_rate_hz=1.0, runs=_TINY_RUNS),
    "nclt-small": _nclt("nclt-small", "convergence tests: small city, a 2x2-block district",
                        (2, 2), city="small", district_m=(132.0, 132.0), frame_rate_hz=1.0,
                        runs={"train_coverage": "split", "max_length_m": 600.0,
                              "n_detour_edges": 1}),
    "nclt-paper": _nclt("nclt-paper", "NCLT-scale: paper city, 4x4-block district, 4+4 runs",
                        (4, 4), city="paper", district_m=(300.0, 300.0), frame_rate_hz=5.0),
    "oxford-tiny": _oxford("oxford-tiny", "CI: tiny city, one short drive and its reverse",
                           (1, 1), city="tiny", frame_rate_hz=4.0,
                           runs={**_TINY_RUNS, "max_length_m": 100.0}),
    "oxford-small": _oxford("oxford-small", "convergence tests: small city, 2x2-block district",
                            (2, 2), city="small", district_m=(198.0, 198.0), frame_rate_hz=5.0,
                            runs={"n_detour_edges": 1}),
    "oxford-paper": _oxford("oxford-paper", "Oxford-scale: paper city, 4x4-block district",
                            (4, 4), city="paper", district_m=(300.0, 300.0), frame_rate_hz=20.0),
}


def dataset_preset(name: str, **changes: object) -> DatasetPreset:
    """A registered preset, with optional field changes."""
    if name not in PRESETS:
        raise ConfigError(f"dataset preset: unknown {name!r}, expected one of {sorted(PRESETS)}")
    return PRESETS[name].replace(**changes) if changes else PRESETS[name]
