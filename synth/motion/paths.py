"""Planar paths for the platform: arc-length parametrised :class:`Path2D`, lane offsets of a
route's centreline polyline (mitre joins, turnaround arcs, merging back onto the lane) and
corner blending (circular fillets, so the curvature stays bounded by 1/corner_radius), plus the
lateral wander of test runs. Offsets are positive to the RIGHT of the direction of travel
(right-hand traffic). Route planning on the road graph is in :mod:`synth.motion.routes`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from leader.errors import GeometryError

F64 = NDArray[np.float64]

UTURN_DEG = 150.0  # a deflection above this at a vertex is a turnaround, not a corner


# ------------------------------------------------------------------------------ offsets
def _unit(v: F64) -> F64:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _right(u: F64) -> F64:
    return np.stack([u[..., 1], -u[..., 0]], axis=-1)


def _deflection(u_a: F64, u_b: F64) -> float:
    """Signed turn angle from direction u_a to u_b (left positive)."""
    return float(np.arctan2(u_a[0] * u_b[1] - u_a[1] * u_b[0], u_a @ u_b))


def _dedup(xy: F64, flags: np.ndarray, *seg_values: F64) -> tuple:
    """Drop repeated points (and the zero-length segments they start)."""
    keep = np.ones(len(xy), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9
    return (xy[keep], flags[keep], *(v[keep[1:]] for v in seg_values))


def offset_polyline(xy_p2: ArrayLike, junction_p: ArrayLike, seg_offset: ArrayLike,
                    uturn_radius_m: float, seg_half_width: ArrayLike | None = None,
                    margin_m: float = 0.3) -> tuple[F64, np.ndarray, F64]:
    """Shift every segment by its offset to the right; mitre joins, arcs for turnarounds.

    Returns the new points, flags (True at corners to be blended with the corner radius,
    False at samples of smooth curves, which are blended with the largest fitting radius) and
    the largest corner radius at each point that keeps the fillet ``margin_m`` inside the
    carriageway, when ``seg_half_width`` (half the road width of every segment) is given.
    """
    n_seg = len(xy_p2) - 1
    half = np.full(n_seg, np.inf) if seg_half_width is None else \
        np.broadcast_to(np.asarray(seg_half_width, np.float64), (n_seg,))
    xy, flags, d, half = _dedup(np.asarray(xy_p2, dtype=np.float64),
                                np.asarray(junction_p, bool),
                                np.broadcast_to(np.asarray(seg_offset, np.float64), (n_seg,)),
                                half)
    u = _unit(np.diff(xy, axis=0))
    r = _right(u)
    seg_len = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    out, attr = [xy[0] + d[0] * r[0]], [(1.0, np.inf)]
    for j in range(1, len(xy) - 1):
        pts, at = _join(xy[j], u[j - 1], u[j], d[j - 1], d[j], bool(flags[j]), uturn_radius_m,
                        min(half[j - 1], half[j]) - margin_m)
        if len(pts) > 1:  # after a turnaround: merge back onto the lane
            merge = _merge_onto_lane(pts[-1], xy[j] + d[j] * r[j], u[j], uturn_radius_m,
                                     0.5 * seg_len[j])
            pts, at = pts + merge, at + [(0.0, np.inf)] * len(merge)
        out += pts
        attr += at
    out.append(xy[-1] + d[-1] * r[-1])
    attr.append((1.0, np.inf))
    pts_out, attr_out = _cut_local_loops(np.array(out), np.array(attr),
                                         4.0 * float(np.abs(d).max()))
    return pts_out, attr_out[:, 0] > 0.5, attr_out[:, 1]


def _segment_hit(p0: F64, p1: F64, q0: F64, q1: F64) -> F64 | None:
    """Intersection point of segments p0-p1 and q0-q1, if they cross."""
    r, s = p1 - p0, q1 - q0
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-12:
        return None
    w = q0 - p0
    t = (w[0] * s[1] - w[1] * s[0]) / den
    u = (w[0] * r[1] - w[1] * r[0]) / den
    return p0 + t * r if 0.0 < t < 1.0 and 0.0 < u < 1.0 else None


def _drop_folds(xy: F64, attr: F64) -> tuple[F64, F64]:
    """Drop vertices where the offset line doubles back on itself (an inward offset longer
    than what is left of a segment; turnarounds are arcs by now, so none is meant)."""
    while len(xy) > 2:
        seg = np.diff(xy, axis=0)
        seg = seg / np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-12)
        back = np.flatnonzero((seg[:-1] * seg[1:]).sum(1) < np.cos(np.radians(UTURN_DEG)))
        if len(back) == 0:
            break
        keep = np.ones(len(xy), dtype=bool)
        keep[back[0] + 1] = False
        xy, attr = xy[keep], attr[keep]
    return xy, attr


def _cut_local_loops(xy: F64, attr: F64, max_loop_m: float,
                     window: int = 12) -> tuple[F64, F64]:
    """Remove the small loops an inward offset makes where it is larger than the local radius
    (a segment crossing one of the next few, less than ``max_loop_m`` further on; longer
    loops are the route passing the same place again): the crossing becomes a corner.
    ``attr`` holds per-point values (flag, radius cap) that travel with the points."""
    xy, attr = _drop_folds(xy, attr)
    pts, at = list(xy), list(attr)
    cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
    i = 0
    while i < len(pts) - 3:
        for j in range(min(i + window, len(pts) - 2), i + 1, -1):
            if cum[j] - cum[i + 1] > max_loop_m:
                continue
            hit = _segment_hit(pts[i], pts[i + 1], pts[j], pts[j + 1])
            if hit is not None:
                caps = [a[1] for a in at[i + 1 : j + 1]]
                pts[i + 1 : j + 1] = [hit]
                at[i + 1 : j + 1] = [np.array([1.0, min(caps)])]
                arr = np.array(pts)
                cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(arr, axis=0), axis=1))]
                break
        i += 1
    return np.array(pts), np.array(at)


def _join(V: F64, u_a: F64, u_b: F64, d_a: float, d_b: float, flag: bool,
          uturn_radius_m: float, room_m: float) -> tuple[list[F64], list[tuple[float, float]]]:
    """Offset point(s) at vertex V with their (corner flag, largest corner radius)."""
    theta = _deflection(u_a, u_b)
    r_a, r_b = _right(u_a), _right(u_b)
    if abs(theta) < 1e-6:
        return [V + 0.5 * (d_a * r_a + d_b * r_b)], [(float(flag), np.inf)]
    if abs(theta) <= np.radians(UTURN_DEG):
        M = np.column_stack([u_a, -u_b])
        t = np.linalg.solve(M, d_b * r_b - d_a * r_a)
        return [V + d_a * r_a + t[0] * u_a], [(float(flag), _radius_cap(theta, d_a, d_b,
                                                                         room_m))]
    pts, _ = _turnaround_arc(V, u_a, theta, d_a, d_b, uturn_radius_m)
    return pts, [(0.0, np.inf)] * len(pts)


def _radius_cap(theta: float, d_a: float, d_b: float, room_m: float) -> float:
    """Largest fillet radius at a corner turning by ``theta`` whose arc stays inside the
    carriageway corner: the arc's middle lies R (1/cos(theta/2) - 1) beyond the mitre point
    towards the inside of the turn, the curb corner there (w/2 - d) / cos(theta/2) beyond it."""
    inner = -np.sign(theta)  # +1: the inside of the turn is on the right
    side = inner * max(d_a, d_b) if inner > 0 else -min(d_a, d_b)  # offset towards the inside
    return float(max(room_m - side, 0.0) / max(1.0 - np.cos(theta / 2), 1e-12))


def _merge_onto_lane(P: F64, lane_xy: F64, u: F64, radius_m: float, room_m: float) -> list[F64]:
    """Points leading from ``P`` (heading ``u``) smoothly onto the lane line through
    ``lane_xy``: the lateral gap decays as (1 + cos) / 2 over a few turning radii."""
    r = _right(u)
    gap = float((P - lane_xy) @ r)
    if abs(gap) < 1e-6:
        return []
    x0 = float((P - lane_xy) @ u)
    length = min(max(4 * radius_m, 4 * abs(gap)), room_m - x0)
    if length <= 0:
        return []
    x = np.linspace(0.0, length, max(int(np.ceil(length / 0.5)), 4) + 1)[1:]
    lateral = gap * (1 + np.cos(np.pi * x / length)) / 2
    return [lane_xy + u * (x0 + xk) + r * lk for xk, lk in zip(x, lateral, strict=True)]


def _turnaround_arc(V: F64, u_a: F64, theta: float, d_a: float, d_b: float,
                    uturn_radius_m: float) -> tuple[list[F64], list[bool]]:
    """Arc turning by ``theta`` from the end of the incoming offset line.

    Its radius joins the two offset lines exactly when (d_a + d_b) / 2 is at least
    ``uturn_radius_m`` on the outside of the turn; otherwise the arc is wider and the next
    segment leads back onto the lane.
    """
    if abs(theta) > np.pi - 1e-6:  # an exact reversal: turn towards the lane on the way back
        theta = np.pi if d_a + d_b >= 0 else -np.pi
    sign = np.sign(theta)
    rho = max(uturn_radius_m, sign * (d_a + d_b) / 2)
    A = V + d_a * _right(u_a)
    left = -_right(u_a)
    C = A + sign * rho * left
    n = max(int(np.ceil(abs(theta) / np.radians(15.0))), 2)
    start = np.arctan2(*(A - C)[::-1])
    step = theta / n
    # a polygon circumscribing the arc (its sides touch the circle at their middles), so that
    # blend_corners turns it back into exactly this circle
    mids = start + step * (np.arange(n) + 0.5)
    reach = rho / np.cos(step / 2)
    pts = [A, *(C + reach * np.array([np.cos(a), np.sin(a)]) for a in mids),
           C + rho * np.array([np.cos(start + theta), np.sin(start + theta)])]
    return pts, [False] * len(pts)


# ------------------------------------------------------------------------------ paths
@dataclass(frozen=True, eq=False)
class Path2D:
    """A planar path sampled densely by arc length ``s_m`` (from 0, strictly increasing).

    ``heading_m`` is unwrapped (radians), ``curvature_m`` = d heading / ds (1/m, left > 0).
    """

    s_m: F64
    xy_m2: F64
    heading_m: F64
    curvature_m: F64

    def __post_init__(self) -> None:
        n = len(self.s_m)
        if n < 2 or self.xy_m2.shape != (n, 2) or self.heading_m.shape != (n,) or \
                self.curvature_m.shape != (n,):
            raise GeometryError(f"Path2D: expected s (M>=2,), xy (M, 2), heading (M,), "
                                f"curvature (M,), got {self.s_m.shape}, {self.xy_m2.shape}, "
                                f"{self.heading_m.shape}, {self.curvature_m.shape}")
        if self.s_m[0] != 0.0 or np.any(np.diff(self.s_m) <= 0):
            raise GeometryError("Path2D.s_m: expected strictly increasing values from 0")

    @property
    def length(self) -> float:
        return float(self.s_m[-1])

    def position(self, s: ArrayLike) -> F64:
        s = np.asarray(s, dtype=np.float64)
        return np.stack([np.interp(s, self.s_m, self.xy_m2[:, 0]),
                         np.interp(s, self.s_m, self.xy_m2[:, 1])], axis=-1)

    def heading(self, s: ArrayLike) -> F64:
        return np.interp(np.asarray(s, dtype=np.float64), self.s_m, self.heading_m)

    def curvature(self, s: ArrayLike) -> F64:
        return np.interp(np.asarray(s, dtype=np.float64), self.s_m, self.curvature_m)

    def nearest_s(self, xy_2: ArrayLike, s_lo: float = 0.0, s_hi: float | None = None) -> float:
        """Arc length of the point of the path nearest to ``xy_2`` within [s_lo, s_hi]."""
        i0 = max(int(np.searchsorted(self.s_m, s_lo)) - 1, 0)
        n = len(self.s_m)
        i1 = n if s_hi is None else min(int(np.searchsorted(self.s_m, s_hi)) + 1, n)
        a, b = self.xy_m2[i0 : i1 - 1], self.xy_m2[i0 + 1 : i1]
        if len(a) == 0:
            return float(self.s_m[min(i0, len(self.s_m) - 1)])
        ab = b - a
        t = np.clip(((np.asarray(xy_2) - a) * ab).sum(1) / np.maximum((ab**2).sum(1), 1e-18),
                    0, 1)
        k = int(np.argmin(np.linalg.norm(a + t[:, None] * ab - xy_2, axis=1)))
        return float(self.s_m[i0 + k] + t[k] * (self.s_m[i0 + k + 1] - self.s_m[i0 + k]))

    def lateral_error(self, xy_n2: ArrayLike) -> F64:
        """Distance from each point to the nearest path sample (global search, for evaluation;
        overestimates by at most half the sample spacing)."""
        from scipy.spatial import cKDTree

        d, _ = cKDTree(self.xy_m2).query(np.asarray(xy_n2, dtype=np.float64).reshape(-1, 2))
        return d

    def reversed(self) -> Path2D:
        """The same curve driven backwards (heading + pi, curvature negated)."""
        return Path2D(self.length - self.s_m[::-1], self.xy_m2[::-1].copy(),
                      self.heading_m[::-1] + np.pi, -self.curvature_m[::-1])

    @staticmethod
    def from_points(xy_n2: ArrayLike, ds: float = 0.1) -> Path2D:
        """Path through dense points: resampled every ``ds``, heading and curvature numeric."""
        xy = np.asarray(xy_n2, dtype=np.float64)
        keep = np.r_[True, np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9]
        xy = xy[keep]
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
        s_new = np.linspace(0.0, s[-1], max(int(np.ceil(s[-1] / ds)), 1) + 1)
        p = np.stack([np.interp(s_new, s, xy[:, 0]), np.interp(s_new, s, xy[:, 1])], axis=1)
        g = np.gradient(p, s_new, axis=0)
        heading = np.unwrap(np.arctan2(g[:, 1], g[:, 0]))
        return Path2D(s_new, p, heading, np.gradient(heading, s_new))


def blend_corners(xy_p2: ArrayLike, corner_p: ArrayLike, corner_radius_m: float | ArrayLike,
                  ds: float = 0.1) -> Path2D:
    """Replace every polyline vertex by a circular fillet tangent to both segments.

    Corner vertices (flag True) get ``corner_radius_m`` (a scalar or one radius per vertex):
    curve samples lying inside a corner's fillet are dropped first (the fillet then spans
    them), and where two fillets compete for one segment it is shared in proportion to their
    needs, so a radius only shrinks where the geometry leaves no room. Curve samples (False)
    get the largest radius that fits, which reproduces the curve they sample. The result is
    lines and arcs, sampled exactly.
    """
    xy = np.asarray(xy_p2, dtype=np.float64)
    keep = np.r_[True, np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9]
    radius = np.broadcast_to(np.asarray(corner_radius_m, dtype=np.float64), (len(xy),))
    xy, radius = xy[keep], np.where(np.asarray(corner_p, dtype=bool), radius, np.nan)[keep]
    if len(xy) < 2:
        raise GeometryError("blend_corners: the polyline needs two distinct points")
    for _ in range(3):
        xy, radius = _drop_samples_inside_corners(xy, radius)
    seg_len, u, theta = _polyline_turns(xy)
    tangent = _share_tangents(seg_len, theta, radius[1:-1])
    path = _sample_primitives(xy[0], float(np.arctan2(u[0, 1], u[0, 0])),
                              *_primitives(seg_len, theta, tangent), ds)
    if np.linalg.norm(path.xy_m2[-1] - xy[-1]) > 1e-6 * max(1.0, path.length):
        raise GeometryError("blend_corners: the blended path does not end at the polyline's "
                            "end (inconsistent fillets)")
    return path


def _polyline_turns(xy: F64) -> tuple[F64, F64, F64]:
    """Segment lengths, unit directions and the signed deflection at each interior vertex."""
    seg = np.diff(xy, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    u = seg / seg_len[:, None]
    cross = u[:-1, 0] * u[1:, 1] - u[:-1, 1] * u[1:, 0]
    return seg_len, u, np.arctan2(cross, (u[:-1] * u[1:]).sum(1))


def _corner_needs(seg_len: F64, theta: F64, radius: F64) -> F64:
    """Tangent length each interior vertex asks for: corners (finite ``radius``) what their
    radius needs, curve samples (NaN) what they can get (half of each neighbouring segment,
    all of it next to a straight vertex or an end)."""
    bent = np.abs(theta) > 1e-6
    straight_before = ~np.r_[False, bent[:-1]]
    straight_after = ~np.r_[bent[1:], False]
    share = np.minimum(seg_len[:-1] * np.where(straight_before, 1.0, 0.5),
                       seg_len[1:] * np.where(straight_after, 1.0, 0.5))
    with np.errstate(invalid="ignore"):
        want = np.where(np.isnan(radius), share, radius * np.tan(np.abs(theta) / 2))
    return np.where(np.abs(theta) > 1e-9, want, 0.0)


def _drop_samples_inside_corners(xy: F64, radius: F64) -> tuple[F64, F64]:
    seg_len, _, theta = _polyline_turns(xy)
    if len(theta) == 0:
        return xy, radius
    need = _corner_needs(seg_len, theta, radius[1:-1])
    s = np.r_[0.0, np.cumsum(seg_len)]
    corner = ~np.isnan(radius)
    drop = np.zeros(len(xy), dtype=bool)
    for j in np.flatnonzero(corner[1:-1]) + 1:
        near = np.abs(s - s[j]) < need[j - 1]
        drop |= near & ~corner
    drop[[0, -1]] = False
    return xy[~drop], radius[~drop]


def _share_tangents(seg_len: F64, theta: F64, radius: F64) -> F64:
    """Tangent lengths: the need of each vertex, scaled down where the two vertices of a
    segment together need more than its length."""
    need = _corner_needs(seg_len, theta, radius)
    need_prev = np.r_[0.0, need[:-1]]  # the other end of the segment before the vertex
    need_next = np.r_[need[1:], 0.0]
    with np.errstate(invalid="ignore", divide="ignore"):
        cap_before = np.where(need + need_prev > seg_len[:-1],
                              seg_len[:-1] * need / (need + need_prev), need)
        cap_after = np.where(need + need_next > seg_len[1:],
                             seg_len[1:] * need / (need + need_next), need)
    return np.nan_to_num(np.minimum(cap_before, cap_after))


def _primitives(seg_len: F64, theta: F64, tangent: F64) -> tuple[F64, F64]:
    """(length, curvature) of the alternating lines and fillet arcs."""
    t_start = np.r_[0.0, tangent]
    t_end = np.r_[tangent, 0.0]
    lengths, curvatures = [], []
    for i, L in enumerate(seg_len):
        lengths.append(max(L - t_start[i] - t_end[i], 0.0))
        curvatures.append(0.0)
        if i < len(theta) and tangent[i] > 0:
            radius = tangent[i] / np.tan(abs(theta[i]) / 2)
            lengths.append(radius * abs(theta[i]))
            curvatures.append(np.sign(theta[i]) / radius)
    return np.array(lengths), np.array(curvatures)


def _sample_primitives(xy0: F64, h0: float, lengths: F64, curvatures: F64, ds: float) -> Path2D:
    """Exact samples of a chain of lines and arcs every ``ds`` (and at the end)."""
    starts_s = np.r_[0.0, np.cumsum(lengths)]
    starts_xy, starts_h = [np.asarray(xy0, dtype=np.float64)], [h0]
    for L, k in zip(lengths, curvatures, strict=True):
        p, h = _advance(starts_xy[-1][None], np.array([starts_h[-1]]), np.array([L]),
                        np.array([k]))
        starts_xy.append(p[0])
        starts_h.append(float(h[0]))
    total = float(starts_s[-1])
    if total <= 0:
        raise GeometryError("blend_corners: the path has zero length")
    s = np.linspace(0.0, total, max(int(np.ceil(total / ds)), 1) + 1)
    k_idx = np.clip(np.searchsorted(starts_s, s, side="right") - 1, 0, len(lengths) - 1)
    local = s - starts_s[k_idx]
    xy, h = _advance(np.array(starts_xy)[k_idx], np.array(starts_h)[k_idx], local,
                     curvatures[k_idx])
    return Path2D(s, xy, h, curvatures[k_idx].astype(np.float64))


def _advance(xy_n2: F64, h_n: F64, u_n: F64, k_n: F64) -> tuple[F64, F64]:
    """Pose after driving arc length u with constant curvature k (closed form)."""
    straight = np.abs(k_n) < 1e-12
    k = np.where(straight, 1.0, k_n)
    h1 = h_n + k_n * u_n
    dx = np.where(straight, u_n * np.cos(h_n), (np.sin(h1) - np.sin(h_n)) / k)
    dy = np.where(straight, u_n * np.sin(h_n), (np.cos(h_n) - np.cos(h1)) / k)
    return xy_n2 + np.stack([dx, dy], axis=-1), h1


# ------------------------------------------------------------------- test-run variety
def wander_offsets(s_m: ArrayLike, amplitude_m: float, wavelength_m: float,
                   rng: np.random.Generator, n_waves: int = 3,
                   curvature_m: ArrayLike | None = None, max_bend: float = 0.3) -> F64:
    """Smooth lateral offsets: a sum of sines with random phases and wavelengths near
    ``wavelength_m``, scaled so that the peak is ``amplitude_m``.

    With ``curvature_m`` the wander fades out in tight turns (where |offset * curvature| would
    exceed ``max_bend``), over ~10 m, so that an offset never folds the inside of a turn.
    """
    s = np.asarray(s_m, dtype=np.float64)
    if amplitude_m == 0:
        return np.zeros_like(s)
    waves = sum(np.sin(2 * np.pi * s / (wavelength_m * rng.uniform(0.6, 1.6))
                       + rng.uniform(0, 2 * np.pi)) for _ in range(n_waves))
    out = amplitude_m * waves / max(float(np.abs(waves).max()), 1e-12)
    if curvature_m is not None and len(s) > 1:
        n = max(int(10.0 / max(float(np.median(np.diff(s))), 1e-6)), 1)
        bend = maximum_filter1d(np.abs(np.asarray(curvature_m, dtype=np.float64)), 2 * n + 1)
        bend = uniform_filter1d(bend, 2 * n + 1) * amplitude_m
        out = out * np.clip(1.0 - bend / max_bend, 0.0, 1.0)
    return out


def offset_path(path: Path2D, offset_m: ArrayLike, ds: float | None = None) -> Path2D:
    """Shift every sample ``offset_m`` (scalar or (M,)) to the right of its heading."""
    d = np.broadcast_to(np.asarray(offset_m, dtype=np.float64), path.s_m.shape)
    h = path.heading_m
    right = np.stack([np.sin(h), -np.cos(h)], axis=1)
    step = float(np.median(np.diff(path.s_m))) if ds is None else ds
    return Path2D.from_points(path.xy_m2 + d[:, None] * right, step)
