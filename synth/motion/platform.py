"""The ego platform in MuJoCo: a chassis on wheels driven along a path over the terrain.

Pitch and roll come from physics, not from a formula: the ground is a MuJoCo height field with
exactly the samples of ``Terrain.heights_hw`` (MuJoCo splits each cell with the same diagonal as
``Terrain.to_mesh``, so the physics ground and the ray-cast ground are one surface), plus
optional speed bumps (capsules lying across the path).

Two presets (:data:`PLATFORMS`):

* ``"segway"`` (NCLT-like): two drive wheels on one axle (stiff tyre springs) and two sprung
  ball casters in front and behind. The chassis rocks about the axle on the caster springs when
  it accelerates, brakes or rolls over bumps, as NCLT's Segway pitches; band-limited random
  roll/pitch torques stand in for what is not modelled (ground roughness below the terrain's
  cell size, the Segway's balancing) and are tuned so that the 5 Hz roll/pitch steps match
  NCLT's body poses (~0.8 / ~1.1 deg std). LiDAR on a mast 1.35 m above the ground;
  differential drive (it can turn on the spot), 1-2 m/s.
* ``"car"`` (Oxford-like): four wheels on sprung slide joints, Ackermann steering of the front
  wheels, 2.7 m wheelbase, 5-12 m/s, LiDAR on the roof ~1.9 m above the ground.

A pure-pursuit controller steers, a PI loop on top of MuJoCo velocity actuators holds the speed
of a curvature- and acceleration-limited speed profile. The body frame is x forward, y left,
z up (FLU) with its origin at the middle of the (rear) axle; the recorded pose is that frame.
Timestep 5 ms, control at 50 Hz: on one core ~50-90x real time (benchmarks/bench_platform.py),
so 20 minutes of driving take ~15-25 s. Deterministic: MuJoCo runs single-threaded, every
random choice (speed profile, vibration) comes from the seed.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh
from numpy.typing import NDArray
from tqdm import tqdm

from leader.errors import ConfigError, LeaderError
from leader.geometry.se3 import pose_from_xyzrpy
from synth.motion.routes import Path2D
from synth.motion.trajectory import Trajectory
from synth.world.terrain import Terrain

F64 = NDArray[np.float64]


class SimulationError(LeaderError, RuntimeError):
    """The platform simulation left its sane envelope (tipped over, stuck, off the ground)."""


@dataclass(frozen=True)
class WheelSpec:
    """A wheel at (x, y) in the body frame (metres, axle height)."""

    name: str
    x: float
    y: float
    radius: float
    load_share: float  # share of the weight this wheel carries at rest (preloads its spring)
    stiffness: float  # suspension spring (N/m); 0 = rigidly mounted
    damping: float  # suspension damper (N s/m)
    travel_m: float = 0.1
    drive: bool = True
    steer: bool = False
    caster: bool = False  # a ball caster (free in every direction), not driven


@dataclass(frozen=True)
class PlatformParams:
    """Mechanics, controller gains and driving style of one platform."""

    name: str
    drive: str  # "differential" | "ackermann"
    wheels: tuple[WheelSpec, ...]
    chassis_mass_kg: float
    chassis_half_m: tuple[float, float, float]
    chassis_com_m: tuple[float, float, float]  # relative to the body origin
    wheel_mass_kg: float
    speed_mps: float  # nominal cruising speed
    speed_jitter: float  # relative amplitude of slow random speed changes
    max_accel: float  # m/s^2, speed profile and command slew limits
    max_decel: float  # m/s^2
    max_lat_accel: float  # m/s^2, slows down in curves
    lookahead_m: float  # pure pursuit: lookahead = lookahead_m + lookahead_gain_s * speed
    lookahead_gain_s: float
    max_steer_rad: float  # front wheel angle of the bicycle model (ackermann only)
    wheel_kv: float  # velocity actuator gain (N m s / rad)
    max_wheel_torque: float
    sensor_xyzrpy: tuple[float, float, float, float, float, float]  # body->sensor mount
    corner_radius_m: float  # path planning defaults for this platform
    uturn_radius_m: float
    lane_mode: str
    max_turn_deg: float  # sharpest turn the route planner may ask for (180: U-turns)
    lateral_shift_m: tuple[float, float]  # run plans: train shift std, test shift size
    timestep_s: float = 0.005
    control_hz: float = 50.0
    friction: float = 1.0
    speed_ki: float = 0.5
    vibration_torque_nm: tuple[float, float] = (0.0, 0.0)  # roll, pitch (std)
    vibration_corr_s: float = 0.15
    extra_bodies_xml: str = field(default="", repr=False)  # MJCF added to the chassis body

    @property
    def T_body_sensor_44(self) -> F64:  # noqa: N802 (the project's pose naming)
        return pose_from_xyzrpy(*self.sensor_xyzrpy)

    @property
    def wheel_radius(self) -> float:
        return max(w.radius for w in self.wheels if w.drive)

    @property
    def track_m(self) -> float:
        ys = [w.y for w in self.wheels if w.drive]
        return max(ys) - min(ys)

    @property
    def min_turn_radius_m(self) -> float:
        """Tightest turn the platform can drive (a differential drive turns on the spot; the
        planner still keeps 0.5 m)."""
        if self.drive == "ackermann":
            return self.wheelbase_m / math.tan(self.max_steer_rad)
        return 0.5

    @property
    def wheelbase_m(self) -> float:
        xs = [w.x for w in self.wheels if not w.caster]
        return max(xs) - min(xs)

    def replace(self, **changes: object) -> PlatformParams:
        return dataclasses.replace(self, **changes)


SEGWAY = PlatformParams(
    name="segway",
    drive="differential",
    wheels=(
        # pneumatic tyres: stiff springs that let the chassis roll a little
        WheelSpec("left", 0.0, 0.29, 0.24, 0.4, 20000.0, 400.0, 0.03),
        WheelSpec("right", 0.0, -0.29, 0.24, 0.4, 20000.0, 400.0, 0.03),
        WheelSpec("front", 0.42, 0.0, 0.07, 0.1, 4000.0, 150.0, 0.06, drive=False, caster=True),
        WheelSpec("rear", -0.42, 0.0, 0.07, 0.1, 4000.0, 150.0, 0.06, drive=False, caster=True),
    ),
    chassis_mass_kg=75.0,
    chassis_half_m=(0.3, 0.25, 0.12),
    chassis_com_m=(0.0, 0.0, 0.2),  # over the axle: the casters share the rest evenly
    wheel_mass_kg=4.0,
    speed_mps=1.4,
    speed_jitter=0.15,
    max_accel=0.6,
    max_decel=0.8,
    max_lat_accel=0.8,
    lookahead_m=1.0,
    lookahead_gain_s=0.4,
    max_steer_rad=np.pi,
    wheel_kv=60.0,
    max_wheel_torque=60.0,
    sensor_xyzrpy=(0.0, 0.0, 1.11, 0.0, 0.0, 0.0),  # 1.35 m above the ground
    vibration_torque_nm=(22.0, 20.0),  # matches NCLT: 5 Hz roll/pitch steps ~0.8/1.1 deg
    corner_radius_m=1.5,
    uturn_radius_m=1.0,
    lane_mode="right",  # keeps right: turnarounds are then exact semicircles of the lane offset
    max_turn_deg=180.0,
    lateral_shift_m=(0.3, 1.0),
    timestep_s=0.005,
)

CAR = PlatformParams(
    name="car",
    drive="ackermann",
    wheels=(
        WheelSpec("fl", 2.7, 0.78, 0.33, 0.24, 30000.0, 2500.0, 0.16, steer=True),
        WheelSpec("fr", 2.7, -0.78, 0.33, 0.24, 30000.0, 2500.0, 0.16, steer=True),
        WheelSpec("rl", 0.0, 0.78, 0.33, 0.26, 30000.0, 2500.0, 0.16),
        WheelSpec("rr", 0.0, -0.78, 0.33, 0.26, 30000.0, 2500.0, 0.16),
    ),
    chassis_mass_kg=1500.0,
    chassis_half_m=(2.2, 0.9, 0.35),
    chassis_com_m=(1.3, 0.0, 0.25),
    wheel_mass_kg=30.0,
    speed_mps=9.0,
    speed_jitter=0.2,
    max_accel=1.5,
    max_decel=2.5,
    max_lat_accel=2.5,
    lookahead_m=3.0,
    lookahead_gain_s=0.5,
    max_steer_rad=0.6,
    wheel_kv=800.0,
    max_wheel_torque=2500.0,
    sensor_xyzrpy=(1.0, 0.0, 1.55, 0.0, 0.0, 0.0),  # roof, ~1.9 m above the ground
    corner_radius_m=6.0,
    uturn_radius_m=5.0,
    lane_mode="right",
    max_turn_deg=100.0,
    lateral_shift_m=(0.15, 0.5),  # a car keeps to its lane
)

PLATFORMS: dict[str, PlatformParams] = {"segway": SEGWAY, "car": CAR}


def platform_preset(name: str, **changes: object) -> PlatformParams:
    """A preset by name, with optional field changes."""
    if name not in PLATFORMS:
        raise ConfigError(f"platform: expected one of {sorted(PLATFORMS)}, got {name!r}")
    return PLATFORMS[name].replace(**changes) if changes else PLATFORMS[name]


@dataclass(frozen=True)
class SpeedBump:
    """A speed bump across the path at arc length ``s_m`` (a capsule, ``height_m`` high and
    ``length_m`` long in the driving direction, ``span_m`` wide)."""

    s_m: float
    height_m: float = 0.07
    length_m: float = 0.5
    span_m: float = 4.0

    @property
    def capsule_radius(self) -> float:
        return (self.length_m**2 / 4 + self.height_m**2) / (2 * self.height_m)


# ----------------------------------------------------------------------------- the model
def crop_terrain(terrain: Terrain, xy_n2: F64, margin_m: float) -> Terrain:
    """The sub-grid covering the points plus a margin: the same samples, fewer of them."""
    x0, y0 = terrain.origin_xy
    h, w = terrain.heights_hw.shape
    cs = terrain.cell_size
    lo = np.floor((xy_n2.min(axis=0) - margin_m - (x0, y0)) / cs).astype(int)
    hi = np.ceil((xy_n2.max(axis=0) + margin_m - (x0, y0)) / cs).astype(int)
    c0, r0 = np.maximum(lo, 0)
    c1, r1 = np.minimum(hi, (w - 1, h - 1))
    if c1 - c0 < 1 or r1 - r0 < 1:
        raise ConfigError("crop_terrain: the path lies outside the terrain grid")
    return Terrain(terrain.heights_hw[r0 : r1 + 1, c0 : c1 + 1],
                   (x0 + c0 * cs, y0 + r0 * cs), cs)


def _hfield_xml(terrain: Terrain) -> tuple[str, str, F64]:
    h, w = terrain.heights_hw.shape
    lo, hi = float(terrain.heights_hw.min()), float(terrain.heights_hw.max())
    span = max(hi - lo, 1e-6)
    rx, ry = (w - 1) * terrain.cell_size / 2, (h - 1) * terrain.cell_size / 2
    asset = f'<hfield name="ground" nrow="{h}" ncol="{w}" size="{rx} {ry} {span} 1.0"/>'
    pos = (terrain.origin_xy[0] + rx, terrain.origin_xy[1] + ry, lo)
    geom = (f'<geom name="ground" type="hfield" hfield="ground" pos="{pos[0]} {pos[1]} '
            f'{pos[2]}" contype="1" conaffinity="2"/>')
    return asset, geom, ((terrain.heights_hw - lo) / span).ravel()


def _bump_xml(bumps: tuple[SpeedBump, ...], path: Path2D, terrain: Terrain) -> str:
    out = []
    for i, bump in enumerate(bumps):
        xy = path.position(bump.s_m)
        yaw = float(path.heading(bump.s_m))
        R = bump.capsule_radius
        z = float(terrain.height(xy[None])[0]) - (R - bump.height_m)
        out.append(f'<geom name="bump{i}" type="capsule" size="{R} {bump.span_m / 2}" '
                   f'pos="{xy[0]} {xy[1]} {z}" euler="{np.pi / 2} 0 {yaw}" '
                   f'contype="1" conaffinity="2"/>')
    return "\n".join(out)


def bump_meshes(bumps: tuple[SpeedBump, ...], path: Path2D, terrain: Terrain) -> trimesh.Trimesh:
    """The speed bumps as one mesh for ray casting (same capsules as in the physics)."""
    parts = []
    for bump in bumps:
        xy = path.position(bump.s_m)
        R = bump.capsule_radius
        cap = trimesh.creation.capsule(height=bump.span_m, radius=R, count=[32, 32])
        T = pose_from_xyzrpy(xy[0], xy[1], float(terrain.height(xy[None])[0]) - (R - bump.height_m),
                             np.pi / 2, 0.0, float(path.heading(bump.s_m)))
        cap.apply_transform(T)
        parts.append(cap)
    return trimesh.util.concatenate(parts) if parts else trimesh.Trimesh()


def _wheel_xml(p: PlatformParams, w: WheelSpec) -> str:
    load = p.chassis_mass_kg * 9.81 * w.load_share
    joints = ""
    if w.stiffness > 0:  # preloaded so that the joint sits at 0 at rest
        joints += (f'<joint name="susp_{w.name}" type="slide" axis="0 0 1" '
                   f'stiffness="{w.stiffness}" springref="{-load / w.stiffness}" '
                   f'damping="{w.damping}" range="{-w.travel_m} {w.travel_m}" limited="true"/>')
    if w.steer:
        joints += (f'<joint name="steer_{w.name}" type="hinge" axis="0 0 1" damping="5" '
                   f'armature="0.5" range="{-1.3 * p.max_steer_rad} {1.3 * p.max_steer_rad}" '
                   f'limited="true"/>')
    spin = (f'<joint name="spin_{w.name}" type="ball" damping="0.002" armature="0.001"/>'
            if w.caster else
            f'<joint name="spin_{w.name}" type="hinge" axis="0 1 0" damping="0.01"/>')
    mass = p.wheel_mass_kg * (0.1 if w.caster else 1.0)
    return (f'<body name="hub_{w.name}" pos="{w.x} {w.y} {w.radius - p.wheel_radius}">{joints}'
            f'<geom type="sphere" size="0.02" mass="{0.25 * mass}" contype="0" conaffinity="0"/>'
            f'<body name="wheel_{w.name}">{spin}<geom name="wheel_{w.name}" type="sphere" '
            f'size="{w.radius}" mass="{mass}" friction="{p.friction} 0.005 0.0001" '
            f'contype="2" conaffinity="1" condim="3"/></body></body>')


def build_model_xml(p: PlatformParams, terrain: Terrain, hfield_asset: str, hfield_geom: str,
                    extra_world: str = "") -> str:
    """MJCF of the ground, the extra geoms and the platform."""
    hx, hy, hz = p.chassis_half_m
    cx, cy, cz = p.chassis_com_m
    wheels = "".join(_wheel_xml(p, w) for w in p.wheels)
    sx, sensor_z = p.sensor_xyzrpy[0], p.sensor_xyzrpy[2]
    actuators = "".join(
        f'<velocity name="drive_{w.name}" joint="spin_{w.name}" kv="{p.wheel_kv}" '
        f'forcerange="{-p.max_wheel_torque} {p.max_wheel_torque}" forcelimited="true"/>'
        for w in p.wheels if w.drive)
    actuators += "".join(
        f'<position name="steer_{w.name}" joint="steer_{w.name}" kp="3000" kv="150"/>'
        for w in p.wheels if w.steer)
    return f"""<mujoco model="{p.name}">
<compiler angle="radian"/>
<option timestep="{p.timestep_s}" integrator="implicitfast"/>
<asset>{hfield_asset}</asset>
<worldbody>{hfield_geom}{extra_world}
<body name="chassis">
<freejoint name="root"/>
<geom name="chassis" type="box" size="{hx} {hy} {hz}" pos="{cx} {cy} {cz}"
 mass="{p.chassis_mass_kg}" contype="2" conaffinity="1"/>
<geom name="mast" type="capsule" fromto="{sx} 0 {cz} {sx} 0 {sensor_z}"
 size="0.03" mass="{0.02 * p.chassis_mass_kg}" contype="0" conaffinity="0"/>
{wheels}{p.extra_bodies_xml}
</body>
</worldbody>
<actuator>{actuators}</actuator>
</mujoco>"""


# ----------------------------------------------------------------------------- control
def speed_profile(path: Path2D, p: PlatformParams, rng: np.random.Generator) -> F64:
    """Target speed at every path sample: nominal speed with slow random variation, capped by
    the lateral acceleration in curves, reachable with the accel/decel limits, 0 at the end."""
    s = path.s_m
    jitter = sum(np.sin(2 * np.pi * s / rng.uniform(40, 200) + rng.uniform(0, 2 * np.pi))
                 for _ in range(3)) / 3
    v = p.speed_mps * (1 + p.speed_jitter * jitter)
    v = np.minimum(v, np.sqrt(p.max_lat_accel / np.maximum(np.abs(path.curvature_m), 1e-9)))
    v[-1] = 0.0
    ds = np.diff(s)
    for i in range(len(v) - 2, -1, -1):  # brake in time for curves and the end
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * p.max_decel * ds[i]))
    v[0] = min(v[0], 0.3)
    for i in range(1, len(v)):  # accelerate gently
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * p.max_accel * ds[i - 1]))
    return v


class _Controller:
    """Pure pursuit on the path + PI speed loop, in plain Python floats (it runs at the
    control rate inside the simulation loop, where numpy's per-call overhead would dominate)."""

    def __init__(self, path: Path2D, p: PlatformParams, v_ref_m: F64) -> None:
        self.xs, self.ys = path.xy_m2[:, 0].tolist(), path.xy_m2[:, 1].tolist()
        self.ss, self.hs, self.vs = path.s_m.tolist(), path.heading_m.tolist(), v_ref_m.tolist()
        self.length, self.p = path.length, p
        self.i, self.s, self.integral, self.v_cmd = 0, 0.0, 0.0, 0.0

    def _d2(self, i: int, x: float, y: float) -> float:
        return (self.xs[i] - x) ** 2 + (self.ys[i] - y) ** 2

    def _track(self, x: float, y: float) -> float:
        """Progress: follow the nearest sample locally (never jumps to another pass)."""
        i, n = self.i, len(self.xs)
        while i + 1 < n and self._d2(i + 1, x, y) <= self._d2(i, x, y):
            i += 1
        while i > 0 and self._d2(i - 1, x, y) < self._d2(i, x, y):
            i -= 1
        self.i = i
        j = min(i, n - 2)
        dx, dy = self.xs[j + 1] - self.xs[j], self.ys[j + 1] - self.ys[j]
        t = ((x - self.xs[j]) * dx + (y - self.ys[j]) * dy) / max(dx * dx + dy * dy, 1e-18)
        if t < 0 and j > 0:
            j -= 1
            dx, dy = self.xs[j + 1] - self.xs[j], self.ys[j + 1] - self.ys[j]
            t = ((x - self.xs[j]) * dx + (y - self.ys[j]) * dy) / max(dx * dx + dy * dy, 1e-18)
        t = min(max(t, 0.0), 1.0)
        return self.ss[j] + t * (self.ss[j + 1] - self.ss[j])

    def _at(self, values: list[float], s: float) -> float:
        k = min(max(bisect.bisect_right(self.ss, s) - 1, 0), len(self.ss) - 2)
        t = (s - self.ss[k]) / (self.ss[k + 1] - self.ss[k])
        return values[k] + min(max(t, 0.0), 1.0) * (values[k + 1] - values[k])

    def update(self, x: float, y: float, yaw: float, v: float,
               dt: float) -> tuple[float, float, float]:
        """(speed command, curvature command, signed cross-track error, left > 0)."""
        self.s = self._track(x, y)
        v_ref = self._at(self.vs, self.s + 0.25 * abs(v))
        s_look = min(self.s + self.p.lookahead_m + self.p.lookahead_gain_s * abs(v), self.length)
        dx, dy = self._at(self.xs, s_look) - x, self._at(self.ys, s_look) - y
        alpha = math.atan2(dy, dx) - yaw
        kappa = 2.0 * math.sin(alpha) / max(math.hypot(dx, dy), 1e-3)
        self.integral = min(max(self.integral + (v_ref - v) * dt, -1.0), 1.0)
        v_cmd = v_ref + self.p.speed_ki * self.integral if v_ref > 0 else 0.0
        # slew-rate limit: no torque steps (they would pitch the chassis on its springs)
        v_cmd = min(max(v_cmd, self.v_cmd - self.p.max_decel * dt),
                    self.v_cmd + self.p.max_accel * dt)
        self.v_cmd = v_cmd
        h = self._at(self.hs, self.s)
        lateral = -(x - self._at(self.xs, self.s)) * math.sin(h) + \
            (y - self._at(self.ys, self.s)) * math.cos(h)
        return max(v_cmd, 0.0), kappa, lateral


def _wheel_commands(p: PlatformParams, v: float, kappa: float) -> tuple[F64, F64]:
    """Spin rates (rad/s) of the driven wheels and angles of the steered ones for a body
    moving at speed v with curvature kappa about the body origin (rigid-body kinematics)."""
    if p.drive == "ackermann":
        kappa = float(np.clip(kappa, -np.tan(p.max_steer_rad) / p.wheelbase_m,
                              np.tan(p.max_steer_rad) / p.wheelbase_m))
    omega = v * kappa
    spins, steers = [], []
    for w in p.wheels:
        vx, vy = v - omega * w.y, omega * w.x
        if w.drive:
            speed = np.hypot(vx, vy) if w.steer else vx
            spins.append(speed / w.radius)
        if w.steer:
            steers.append(np.arctan2(vy, vx) if abs(vx) > 1e-6 else 0.0)
    return np.array(spins), np.array(steers)


# ----------------------------------------------------------------------------- driving
@dataclass
class DriveResult:
    """What :func:`simulate` produced, with diagnostics for tests and reports."""

    trajectory: Trajectory
    s_m: F64  # progress along the path at every recorded sample
    speed_mps: F64
    lateral_error_m: F64  # controller's signed cross-track error (left of the path > 0)
    sim_s: float
    wall_s: float

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / max(self.wall_s, 1e-9)


@dataclass
class _Sim:
    model: mujoco.MjModel
    data: mujoco.MjData
    chassis: int
    drive_act: np.ndarray
    steer_act: np.ndarray


def _make_sim(path: Path2D, terrain: Terrain, p: PlatformParams,
              bumps: tuple[SpeedBump, ...]) -> _Sim:
    ground = crop_terrain(terrain, path.xy_m2, margin_m=30.0)
    asset, geom, data = _hfield_xml(ground)
    model = mujoco.MjModel.from_xml_string(
        build_model_xml(p, ground, asset, geom, _bump_xml(bumps, path, terrain)))
    model.hfield_data[:] = data
    names = [model.actuator(i).name for i in range(model.nu)]
    return _Sim(model, mujoco.MjData(model),
                mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "chassis"),
                np.array([i for i, n in enumerate(names) if n.startswith("drive_")]),
                np.array([i for i, n in enumerate(names) if n.startswith("steer_")]))


def _place_at_start(sim: _Sim, path: Path2D, terrain: Terrain, p: PlatformParams) -> None:
    xy = path.position(0.0)
    yaw = float(path.heading(0.0))
    ahead = path.position(min(2.0, path.length)) - xy
    z = float(terrain.height(np.vstack([xy, xy + ahead])).max()) + p.wheel_radius + 0.03
    sim.data.qpos[:3] = (xy[0], xy[1], z)
    sim.data.qpos[3:7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    mujoco.mj_forward(sim.model, sim.data)


def _body_state(sim: _Sim) -> tuple[float, float, float, float]:
    """x, y, yaw and forward speed of the chassis."""
    R = sim.data.xmat[sim.chassis]
    vel = sim.data.qvel
    forward = vel[0] * R[0] + vel[1] * R[3] + vel[2] * R[6]
    pos = sim.data.xpos[sim.chassis]
    return float(pos[0]), float(pos[1]), math.atan2(R[3], R[0]), float(forward)


def _check_sane(sim: _Sim, terrain: Terrain, p: PlatformParams, t: float) -> None:
    R = sim.data.xmat[sim.chassis].reshape(3, 3)
    pos = sim.data.xpos[sim.chassis]
    height = pos[2] - float(terrain.height(pos[None, :2])[0])
    if R[2, 2] < np.cos(np.radians(40)) or not -0.5 * p.wheel_radius < height < 3 * p.wheel_radius:
        raise SimulationError(f"platform {p.name!r} left the ground or tipped over at t={t:.2f} s "
                              f"(height above terrain {height:.2f} m, tilt "
                              f"{np.degrees(np.arccos(np.clip(R[2, 2], -1, 1))):.1f} deg)")


def simulate(path: Path2D, terrain: Terrain, platform: PlatformParams, *, seed: int = 0,
             record_hz: float = 100.0, duration_s: float | None = None, start_time_us: int = 0,
             bumps: tuple[SpeedBump, ...] = (), settle_s: float = 1.0,
             progress: bool = False) -> DriveResult:
    """Drive ``path`` from its start until its end (or ``duration_s``), recording the body pose
    at ``record_hz`` (a whole number of physics steps); time 0 is after settling."""
    p = platform
    rng = np.random.default_rng(seed)
    sim = _make_sim(path, terrain, p, bumps)
    _place_at_start(sim, path, terrain, p)
    n_ctrl = _steps_per_period(p.control_hz, p.timestep_s, "control_hz")
    n_rec = _steps_per_period(record_hz, p.timestep_s, "record_hz")
    chunk = int(np.gcd(n_ctrl, n_rec))
    n_check = chunk * max(round(0.1 / (chunk * p.timestep_s)), 1)  # sanity checks at ~10 Hz
    ctl = _Controller(path, p, speed_profile(path, p, rng))
    shake = _Vibration(p, n_ctrl * p.timestep_s, rng)
    mujoco.mj_step(sim.model, sim.data, nstep=max(round(settle_s / p.timestep_s), 1))
    expected = path.length / max(0.3 * p.speed_mps, 0.1) + 60.0
    limit = duration_s if duration_s is not None else expected
    rec: dict[str, list] = {"t": [], "T": [], "s": [], "v": [], "e": []}
    wall0 = time.perf_counter()
    bar = tqdm(total=round(path.length), unit="m", desc=f"drive {p.name}", disable=not progress)
    step, cmd = 0, (0.0, 0.0, 0.0)
    dt_us = round(p.timestep_s * 1e6)
    while True:
        x, y, yaw, v = _body_state(sim)
        if step % n_ctrl == 0:
            cmd = ctl.update(x, y, yaw, v, n_ctrl * p.timestep_s)
            _apply(sim, p, cmd[0], cmd[1])
            shake.apply(sim)
        if step % n_rec == 0:
            _record(rec, sim, start_time_us + step * dt_us, ctl.s, v, cmd[2])
        if step % n_check == 0:
            _check_sane(sim, terrain, p, step * p.timestep_s)
            bar.update(max(round(ctl.s) - bar.n, 0))
        done = ctl.s >= path.length - 0.3
        if (done and step % n_rec == 0) or step * p.timestep_s >= limit:
            break
        mujoco.mj_step(sim.model, sim.data, nstep=chunk)
        step += chunk
    bar.close()
    if duration_s is None and not done:
        raise SimulationError(f"platform {p.name!r} did not reach the end of the {path.length:.0f}"
                              f" m path within {limit:.0f} s (stopped at s={ctl.s:.1f} m)")
    return _result(rec, step * p.timestep_s, time.perf_counter() - wall0)


class _Vibration:
    """Band-limited random roll/pitch torques on the chassis (Ornstein-Uhlenbeck, one per
    axis): they stand in for what the model leaves out (ground roughness below the terrain's
    cell size, slab joints, the self-balancing of NCLT's Segway). The chassis answers on its
    springs and dampers, so the resulting attitude motion has the platform's own dynamics."""

    def __init__(self, p: PlatformParams, dt: float, rng: np.random.Generator) -> None:
        self.sigma = np.asarray(p.vibration_torque_nm, dtype=np.float64)
        self.decay = math.exp(-dt / p.vibration_corr_s)
        self.rng = rng
        self.tau = self.sigma * rng.normal(size=2)

    def apply(self, sim: _Sim) -> None:
        if not self.sigma.any():
            return
        kick = math.sqrt(1 - self.decay**2) * self.rng.normal(size=2)
        self.tau = self.decay * self.tau + self.sigma * kick
        R = sim.data.xmat[sim.chassis].reshape(3, 3)
        sim.data.xfrc_applied[sim.chassis, 3:6] = R[:, 0] * self.tau[0] + R[:, 1] * self.tau[1]


def _steps_per_period(rate_hz: float, timestep_s: float, name: str) -> int:
    n = 1.0 / (rate_hz * timestep_s)
    if rate_hz <= 0 or n < 1 - 1e-9 or abs(n - round(n)) > 1e-6:
        raise ConfigError(f"{name}: {rate_hz} Hz is not a whole number of {timestep_s} s "
                          f"physics steps")
    return round(n)


def _apply(sim: _Sim, p: PlatformParams, v: float, kappa: float) -> None:
    spins, steers = _wheel_commands(p, v, kappa)
    sim.data.ctrl[sim.drive_act] = spins
    if len(sim.steer_act):
        sim.data.ctrl[sim.steer_act] = steers


def _record(rec: dict[str, list], sim: _Sim, t_us: int, s: float, v: float, e: float) -> None:
    T = np.eye(4)
    T[:3, :3] = sim.data.xmat[sim.chassis].reshape(3, 3)
    T[:3, 3] = sim.data.xpos[sim.chassis]
    for key, val in zip("tTsve", (t_us, T, s, v, e), strict=True):
        rec[key].append(val)


def _result(rec: dict[str, list], sim_s: float, wall_s: float) -> DriveResult:
    traj = Trajectory(np.array(rec["t"], dtype=np.int64), np.array(rec["T"]))
    return DriveResult(traj, np.array(rec["s"]), np.array(rec["v"]), np.array(rec["e"]),
                       sim_s, wall_s)


def drive(path: Path2D, terrain: Terrain, platform: PlatformParams, *, seed: int = 0,
          record_hz: float = 100.0, duration_s: float | None = None, start_time_us: int = 0,
          bumps: tuple[SpeedBump, ...] = (), progress: bool = False) -> Trajectory:
    """Body poses of ``platform`` driven along ``path`` over ``terrain`` (see :func:`simulate`)."""
    return simulate(path, terrain, platform, seed=seed, record_hz=record_hz,
                    duration_s=duration_s, start_time_us=start_time_us, bumps=bumps,
                    progress=progress).trajectory


def follow_trajectory(traj: Trajectory, terrain: Terrain, platform: PlatformParams, *,
                      seed: int = 0, record_hz: float = 100.0, smooth_m: float = 1.0,
                      start_time_us: int | None = None) -> Trajectory:
    """Drive the physics platform along the XY track of a (real) trajectory.

    The track is smoothed over ``smooth_m`` (stops and turns on the spot become short arcs) and
    followed with the platform's own speed profile, so timestamps are the simulation's.
    """
    xy = traj.positions_n3[:, :2]
    keep = np.r_[True, np.linalg.norm(np.diff(xy, axis=0), axis=1) > 0.05]
    path = Path2D.from_points(xy[keep], 0.1)
    k = max(int(smooth_m / 0.1), 1)
    if k > 1 and len(path.s_m) > 2 * k:
        kernel = np.hanning(2 * k + 1)
        kernel /= kernel.sum()
        pad = np.pad(path.xy_m2, ((k, k), (0, 0)), mode="edge")
        smooth = np.stack([np.convolve(pad[:, i], kernel, mode="valid") for i in range(2)], 1)
        path = Path2D.from_points(smooth, 0.1)
    t0 = int(traj.times_us[0]) if start_time_us is None else start_time_us
    return drive(path, terrain, platform, seed=seed, record_hz=record_hz, start_time_us=t0)
