"""Building footprints, lot layouts and facade relief.

A lot is an axis-aligned rectangle centred at the origin of its own frame. Layouts are built in
that frame (so one layout can be stamped onto several lots, rotated by multiples of 90 degrees:
repeated blocks make distant places look alike) and placed into the world afterwards.
Footprints are unions of rectangles: a rectangle, an L (two), a courtyard ring (four).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from synth.world.shapes import Part, box

F64 = NDArray[np.float64]
SIDES = 4  # facade sides of a rectangle: 0 = +x, 1 = +y, 2 = -x, 3 = -y


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle: centre and half extents."""

    cx: float
    cy: float
    hx: float
    hy: float

    def rotated(self, k: int) -> Rect:
        """Rotated by k * 90 degrees counter-clockwise about the origin."""
        r = self
        for _ in range(k % 4):
            r = Rect(-r.cy, r.cx, r.hy, r.hx)
        return r

    def shifted(self, dx: float, dy: float) -> Rect:
        return Rect(self.cx + dx, self.cy + dy, self.hx, self.hy)

    def boundary(self, step: float = 2.0) -> F64:
        """Points along the outline, at most ``step`` apart (corners included)."""
        nx = max(int(np.ceil(2 * self.hx / step)), 1)
        ny = max(int(np.ceil(2 * self.hy / step)), 1)
        x0, x1 = self.cx - self.hx, self.cx + self.hx
        y0, y1 = self.cy - self.hy, self.cy + self.hy
        xs, ys = np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)
        return np.vstack([np.column_stack([xs, np.full_like(xs, y0)]),
                          np.column_stack([xs, np.full_like(xs, y1)]),
                          np.column_stack([np.full_like(ys, x0), ys]),
                          np.column_stack([np.full_like(ys, x1), ys])])


@dataclass(frozen=True)
class FacadeStyle:
    """Relief of a facade: pilasters, floor bands, cornice, glass bands, balconies."""

    floor_height: float
    pilaster_spacing: float  # 0 disables pilasters
    pilaster_depth: float
    bands: bool
    glass: bool
    balcony_every: int  # 0 disables balconies; else every n-th bay from the first floor
    reflectivity: float
    glass_reflectivity: float = 0.05


@dataclass(frozen=True)
class BuildingSpec:
    """A building in lot coordinates; ``relief[i][s]`` says whether side s of rect i has relief."""

    rects: tuple[Rect, ...]
    floors: int
    style: FacadeStyle
    relief: tuple[tuple[bool, bool, bool, bool], ...]
    kind: str  # "rect" | "L" | "courtyard" | "tower"

    def rotated(self, k: int) -> BuildingSpec:
        relief = tuple(tuple(r[(s - k) % SIDES] for s in range(SIDES)) for r in self.relief)
        return replace(self, rects=tuple(r.rotated(k) for r in self.rects), relief=relief)

    def shifted(self, dx: float, dy: float) -> BuildingSpec:
        return replace(self, rects=tuple(r.shifted(dx, dy) for r in self.rects))

    def height(self) -> float:
        return self.floors * self.style.floor_height

    def boundary(self) -> F64:
        return np.vstack([r.boundary() for r in self.rects])


@dataclass(frozen=True)
class Segment:
    """A straight wall or fence run in lot coordinates."""

    p0: tuple[float, float]
    p1: tuple[float, float]
    kind: str  # "wall" | "fence"

    def rotated(self, k: int) -> Segment:
        def rot(p: tuple[float, float]) -> tuple[float, float]:
            x, y = p
            for _ in range(k % 4):
                x, y = -y, x
            return (x, y)

        return replace(self, p0=rot(self.p0), p1=rot(self.p1))

    def shifted(self, dx: float, dy: float) -> Segment:
        return replace(self, p0=(self.p0[0] + dx, self.p0[1] + dy),
                       p1=(self.p1[0] + dx, self.p1[1] + dy))


@dataclass(frozen=True)
class LotLayout:
    buildings: tuple[BuildingSpec, ...]
    segments: tuple[Segment, ...]

    def placed(self, k: int, dx: float, dy: float) -> LotLayout:
        return LotLayout(tuple(b.rotated(k).shifted(dx, dy) for b in self.buildings),
                         tuple(s.rotated(k).shifted(dx, dy) for s in self.segments))


# ----------------------------------------------------------------------------- facade relief


def _facade_frame(rect: Rect, side: int) -> tuple[F64, F64, F64, float, float]:
    """(plane centre, outward normal, tangent, half length, yaw) of one side of a rect."""
    theta = side * np.pi / 2
    n = np.array([np.cos(theta), np.sin(theta)]).round(12)
    t = np.array([-n[1], n[0]])
    depth, half = (rect.hx, rect.hy) if side % 2 == 0 else (rect.hy, rect.hx)
    return np.array([rect.cx, rect.cy]) + n * depth, n, t, half, theta


def _facade_box(frame: tuple, u0: float, u1: float, n0: float, n1: float, z0: float,
                z1: float) -> Part:
    pc, n, t, _, yaw = frame
    c = pc + n * (n0 + n1) / 2 + t * (u0 + u1) / 2
    return box((c[0], c[1], (z0 + z1) / 2), ((n1 - n0) / 2, (u1 - u0) / 2, (z1 - z0) / 2), yaw)


def facade_parts(rect: Rect, side: int, style: FacadeStyle, floors: int, base: float
                 ) -> tuple[list[Part], list[Part]]:
    """Relief boxes (wall material) and glass boxes of one facade."""
    frame = _facade_frame(rect, side)
    L, fh = frame[3], style.floor_height
    top = base + floors * fh
    wall: list[Part] = [_facade_box(frame, -L, L, 0.0, 0.3, top - 0.4, top + 0.3)]  # cornice
    glass: list[Part] = []
    if style.bands:
        wall += [_facade_box(frame, -L, L, 0.0, 0.15, base + f * fh - 0.15, base + f * fh + 0.15)
                 for f in range(1, floors)]
    n_bays = max(round(2 * L / style.pilaster_spacing), 1) if style.pilaster_spacing else 1
    bay = 2 * L / n_bays
    if style.pilaster_spacing:
        for k in range(n_bays + 1):
            u = -L + k * bay
            wall.append(_facade_box(frame, u - 0.25, u + 0.25, 0.0, style.pilaster_depth, base,
                                    top))
    if style.glass:
        glass += [_facade_box(frame, -L + 0.3, L - 0.3, 0.0, 0.03, base + f * fh + 0.9,
                              base + (f + 1) * fh - 0.5) for f in range(floors)]
    if style.balcony_every and bay > 2.0:
        for f in range(1, floors):
            z = base + f * fh
            for b in range(0, n_bays, style.balcony_every):
                u0, u1 = -L + b * bay + 0.4, -L + (b + 1) * bay - 0.4
                wall.append(_facade_box(frame, u0, u1, 0.0, 1.2, z, z + 0.15))
                wall.append(_facade_box(frame, u0, u1, 1.15, 1.2, z + 0.15, z + 1.05))
    return wall, glass


def building_parts(spec: BuildingSpec, base: float, sink: float = 0.5
                   ) -> tuple[list[Part], list[Part]]:
    """Wall parts (main boxes + relief) and glass parts of a building standing at ``base``."""
    top = base + spec.height()
    wall: list[Part] = []
    glass: list[Part] = []
    for rect, relief in zip(spec.rects, spec.relief, strict=True):
        wall.append(box((rect.cx, rect.cy, (base - sink + top) / 2),
                        (rect.hx, rect.hy, (top - base + sink) / 2)))
        for side in range(SIDES):
            if relief[side]:
                w, g = facade_parts(rect, side, spec.style, spec.floors, base)
                wall += w
                glass += g
    return wall, glass


# ----------------------------------------------------------------------------- lot layouts


@dataclass(frozen=True)
class LayoutParams:
    floors: tuple[int, int] = (2, 7)
    tower_floors: tuple[int, int] = (8, 15)
    depth: tuple[float, float] = (10.0, 16.0)
    width: tuple[float, float] = (12.0, 28.0)
    gap_probability: float = 0.15
    row_probability: float = 0.4  # a side of identical row houses
    l_shape_probability: float = 0.5
    wall_probability: float = 0.5  # else fence, for runs that close gaps and tower lots


def _split(length: float, lo: float, hi: float, rng: np.random.Generator) -> list[float]:
    """Cut ``length`` into pieces in [lo, hi] (the last piece absorbs the remainder)."""
    cuts = [0.0]
    while length - cuts[-1] > hi:
        cuts.append(cuts[-1] + rng.uniform(lo, hi))
    if length - cuts[-1] < lo and len(cuts) > 1:
        cuts.pop()
    return [*cuts, length]


def _floors(rng: np.random.Generator, bounds: tuple[int, int]) -> int:
    return int(rng.integers(bounds[0], bounds[1] + 1))


def _one_side(relief_side: int) -> tuple[bool, bool, bool, bool]:
    return tuple(s == relief_side for s in range(SIDES))  # type: ignore[return-value]


def perimeter_layout(W: float, H: float, styles: list[FacadeStyle], p: LayoutParams,
                     rng: np.random.Generator) -> LotLayout:
    """Buildings along the four lot sides around an inner yard; gaps closed by walls/fences."""
    d = min(rng.uniform(*p.depth), min(W, H) / 2 - 3.0)
    style = styles[int(rng.integers(len(styles)))]
    fl = _floors(rng, p.floors)
    runs = [  # (axis, start, length, fixed coordinate of the outer edge, relief side)
        (0, -W / 2, W, -H / 2, 3), (0, -W / 2, W, H / 2, 1),
        (1, -H / 2 + d, H - 2 * d, -W / 2, 2), (1, -H / 2 + d, H - 2 * d, W / 2, 0),
    ]
    buildings: list[BuildingSpec] = []
    segments: list[Segment] = []
    for axis, start, length, edge, side in runs:
        row = rng.random() < p.row_probability  # identical row houses: repeated facades
        if row:
            n = max(round(length / rng.uniform(10.0, 16.0)), 1)
            cuts = list(np.linspace(0.0, length, n + 1))
        else:
            cuts = _split(length, *p.width, rng)
        inward = -np.sign(edge) * d / 2
        for a, b in itertools.pairwise(cuts):
            lo, hi = start + a, start + b
            if not row and rng.random() < p.gap_probability:
                kind = "wall" if rng.random() < p.wall_probability else "fence"
                seg = ((lo, edge), (hi, edge)) if axis == 0 else ((edge, lo), (edge, hi))
                segments.append(Segment(*seg, kind))
                continue
            mid, half = (lo + hi) / 2, (hi - lo) / 2 - 0.05
            rect = (Rect(mid, edge + inward, half, d / 2) if axis == 0
                    else Rect(edge + inward, mid, d / 2, half))
            if not row and rng.random() < 0.3:  # vary the street: another style or height
                style, fl = styles[int(rng.integers(len(styles)))], _floors(rng, p.floors)
            buildings.append(BuildingSpec((rect,), fl, style, (_one_side(side),), "rect"))
    return LotLayout(tuple(_merge_corner_l(buildings, rng, p)), tuple(segments))


def _merge_corner_l(buildings: list[BuildingSpec], rng: np.random.Generator, p: LayoutParams
                    ) -> list[BuildingSpec]:
    """Join the first south-side and first west-side buildings into an L when they touch."""
    if len(buildings) < 2 or rng.random() >= p.l_shape_probability:
        return buildings
    south = min((b for b in buildings if b.relief[0][3]), default=None,
                key=lambda b: b.rects[0].cx)
    west = min((b for b in buildings if b.relief[0][2]), default=None,
               key=lambda b: b.rects[0].cy)
    if south is None or west is None:
        return buildings
    s, w = south.rects[0], west.rects[0]
    touching = (abs((s.cx - s.hx) - (w.cx - w.hx)) < 0.2
                and abs((w.cy - w.hy) - (s.cy + s.hy)) < 0.2)
    if not touching:
        return buildings
    relief = ((False, False, True, True), (False, False, True, False))
    merged = BuildingSpec((s, w), south.floors, south.style, relief, "L")
    return [b for b in buildings if b is not south and b is not west] + [merged]


def courtyard_layout(W: float, H: float, styles: list[FacadeStyle], p: LayoutParams,
                     rng: np.random.Generator) -> LotLayout:
    """One building filling the lot as a ring around a courtyard."""
    d = min(rng.uniform(*p.depth), min(W, H) / 2 - 3.0)
    rects = (Rect(0.0, -H / 2 + d / 2, W / 2, d / 2), Rect(0.0, H / 2 - d / 2, W / 2, d / 2),
             Rect(-W / 2 + d / 2, 0.0, d / 2, H / 2 - d),
             Rect(W / 2 - d / 2, 0.0, d / 2, H / 2 - d))
    relief = (_one_side(3), _one_side(1), _one_side(2), _one_side(0))
    style = styles[int(rng.integers(len(styles)))]
    return LotLayout((BuildingSpec(rects, _floors(rng, p.floors), style, relief, "courtyard"),), ())


def tower_layout(W: float, H: float, styles: list[FacadeStyle], p: LayoutParams,
                 rng: np.random.Generator) -> LotLayout:
    """One to four detached towers (rectangles or L-shapes) in a walled or fenced lot."""
    nx, ny = (2 if W > 40 else 1), (2 if H > 40 else 1)
    cw, ch = W / nx, H / ny
    style = styles[int(rng.integers(len(styles)))]
    buildings = []
    for i in range(nx):
        for j in range(ny):
            cx, cy = -W / 2 + (i + 0.5) * cw, -H / 2 + (j + 0.5) * ch
            hx, hy = cw / 2 - rng.uniform(3.0, 5.0), ch / 2 - rng.uniform(3.0, 5.0)
            if hx < 4 or hy < 4:
                continue
            fl = _floors(rng, p.tower_floors)
            if rng.random() < p.l_shape_probability / 2:
                a = Rect(cx - hx / 2, cy, hx / 2, hy)
                b = Rect(cx + hx / 2, cy - hy / 2, hx / 2, hy / 2)
                relief = ((True, True, True, True), (True, True, False, True))
                buildings.append(BuildingSpec((a, b), fl, style, relief, "L"))
            else:
                buildings.append(BuildingSpec((Rect(cx, cy, hx, hy),), fl, style,
                                              ((True,) * 4,), "tower"))
    kind = "wall" if rng.random() < p.wall_probability else "fence"
    gate = 3.0
    corners = [(-W / 2, -H / 2), (W / 2, -H / 2), (W / 2, H / 2), (-W / 2, H / 2)]
    segments = [Segment(corners[k], corners[(k + 1) % 4], kind) for k in range(1, 4)]
    segments += [Segment((-W / 2, -H / 2), (-gate, -H / 2), kind),
                 Segment((gate, -H / 2), (W / 2, -H / 2), kind)]
    return LotLayout(tuple(buildings), tuple(segments))


LAYOUTS = {"perimeter": perimeter_layout, "courtyard": courtyard_layout, "towers": tower_layout}
LAYOUT_WEIGHTS = {"perimeter": 0.6, "courtyard": 0.15, "towers": 0.25}


def random_layout(W: float, H: float, styles: list[FacadeStyle], p: LayoutParams,
                  rng: np.random.Generator) -> LotLayout:
    """A layout of a random kind (perimeter blocks need room for a yard)."""
    names = list(LAYOUTS)
    weights = np.array([LAYOUT_WEIGHTS[n] for n in names])
    name = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    if min(W, H) < 28.0:
        name = "towers"
    return LAYOUTS[name](W, H, styles, p, rng)


def random_style(rng: np.random.Generator, relief_probability: float,
                 balcony_probability: float) -> FacadeStyle:
    """A facade style; plain (no relief) with probability 1 - relief_probability."""
    relief = rng.random() < relief_probability
    return FacadeStyle(
        floor_height=float(rng.uniform(3.0, 3.6)),
        pilaster_spacing=float(rng.uniform(3.5, 7.0)) if relief else 0.0,
        pilaster_depth=float(rng.uniform(0.15, 0.45)),
        bands=bool(relief and rng.random() < 0.7),
        glass=bool(rng.random() < 0.8),
        balcony_every=int(rng.integers(1, 4)) if relief and rng.random() < balcony_probability
        else 0,
        reflectivity=float(rng.uniform(0.25, 0.7)),
    )
