"""Checks of a sequence's scan files: pairing with the poses, sizes, content statistics, and
the ground plane that the rectification finds.

Sizes are judged from ``stat`` alone (a truncated NCLT or Oxford .bin is not a whole number of
records); content is parsed on a sample of the scans, or on all of them with ``deep``; the
ground plane is fitted on a few scans (``CheckConfig.ground_scans``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from leader.check.findings import Finding, Severity, finding
from leader.check.inventory import SCAN_RECORD_BYTES, CheckContext, SequenceData
from leader.data.learning import preprocess_config_for
from leader.errors import FormatError, GeometryError
from leader.geometry.rectify import UP_TURNS, PlaneFit, estimate_ground_plane, turn_up
from leader.preprocess import PreprocessConfig, filter_range


def check_scan_pairing(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """Ground-truth rows without a scan file (error), scans without a pose, scans outside the
    pose time range, and the largest scan-to-pose time gap."""
    gt = seq.ground_truth
    if gt is None or ctx.config.ground_truth_only or not len(gt.timestamps_n):
        return []
    scans, poses = seq.scan_ts_n, np.unique(gt.timestamps_n)
    missing = poses[~np.isin(poses, scans)]
    out = []
    if missing.size:
        out.append(finding("scan_files", Severity.ERROR,
                           f"{missing.size} of {poses.size} posed frames have no scan file "
                           f"(first {ctx.spec.scan_path('', seq.name, int(missing[0])).name})",
                           sequence=seq.name, path=seq.scan_dir, frames=missing))
    if not scans.size:
        return out
    unposed = int((~np.isin(scans, poses)).sum())
    outside = scans[(scans < poses[0]) | (scans > poses[-1])]
    # the nearest pose is the first one at or after the scan, or the one before it
    after = np.minimum(np.searchsorted(poses, scans), poses.size - 1)
    before = np.maximum(after - 1, 0)
    gap_s = np.minimum(np.abs(poses[after] - scans), np.abs(scans - poses[before])) / 1e6
    out.append(finding("scan_pairing", Severity.INFO,
                       f"{scans.size} scans, {scans.size - unposed} with a pose; largest "
                       f"scan-to-pose gap {gap_s.max():.3f} s", sequence=seq.name,
                       path=seq.scan_dir, count=scans.size,
                       values={"scans": scans.size, "unposed_scans": unposed,
                               "max_scan_pose_gap_s": float(gap_s.max())}))
    if outside.size:
        out.append(finding("scan_pairing", Severity.WARNING,
                           f"{outside.size} scans lie outside the pose time range",
                           sequence=seq.name, path=seq.scan_dir, frames=outside))
    inside = (scans >= poses[0]) & (scans <= poses[-1])
    if inside.any() and gap_s[inside].max() > ctx.config.max_pose_gap_s:
        far = scans[inside & (gap_s > ctx.config.max_pose_gap_s)]
        out.append(finding("scan_pairing", Severity.WARNING,
                           f"{far.size} scans are more than {ctx.config.max_pose_gap_s:g} s from "
                           "any pose (holes in the ground truth)", sequence=seq.name,
                           path=seq.scan_dir, frames=far))
    return out


def check_scan_sizes(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """Zero-length and truncated scan files (errors); too few points (warning)."""
    if not len(seq.scan_paths):
        return []
    record = SCAN_RECORD_BYTES.get(ctx.spec.layout.scan_format)
    truncated = (f"are truncated (size not a multiple of {record} bytes)" if record
                 else "are truncated (wrong file signature)")
    out = []
    for mask, reason in ((seq.empty_n, "are zero-length"), (seq.truncated_n, truncated)):
        if mask.any():
            first = seq.scan_paths[int(np.argmax(mask))].name
            out.append(finding("scan_files", Severity.ERROR,
                               f"{mask.sum()} scan files {reason} (first {first})",
                               sequence=seq.name, path=seq.scan_dir, frames=seq.scan_ts_n[mask]))
    if record:
        points = seq.scan_sizes_n // record
        few = (points < ctx.config.min_points) & seq.sound_n
        out.append(finding("scan_points", Severity.INFO,
                           f"points per scan: min {points.min()}, median "
                           f"{int(np.median(points))}, max {points.max()}", sequence=seq.name,
                           path=seq.scan_dir, values={"points_median": float(np.median(points)),
                                                      "points_min": float(points.min())}))
        if few.any():
            out.append(finding("scan_points", Severity.WARNING,
                               f"{few.sum()} scans hold fewer than {ctx.config.min_points} points",
                               sequence=seq.name, path=seq.scan_dir, frames=seq.scan_ts_n[few]))
    return out


def _sample(n: int, deep: bool, size: int) -> np.ndarray:
    """Indices of the scans to parse: all with ``deep``, else ``size`` spread evenly."""
    if deep or n <= size:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, size).round().astype(np.int64))


def check_scan_content(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """Parse scans (a sample, or all with ``deep``): unreadable or non-finite ones (errors) and
    range statistics (info)."""
    if not len(seq.scan_paths):
        return []
    sound = np.flatnonzero(seq.sound_n)
    picked = sound[_sample(len(sound), ctx.config.deep, ctx.config.sample_scans)]
    corrupt, ranges = [], []
    for i in tqdm(picked, desc=f"parse {seq.name}", unit="scan", leave=False,
                  disable=not ctx.config.progress):
        try:
            pts = ctx.spec.read_scan(seq.scan_paths[i]).points
        except (FormatError, ValueError, OSError):
            corrupt.append(i)
            continue
        r = np.linalg.norm(pts, axis=1)
        if not np.all(np.isfinite(r)):
            corrupt.append(i)
        elif len(r):
            ranges.append(np.quantile(r, [0.0, 0.5, 0.99, 1.0]))
    out = []
    if corrupt:
        out.append(finding("scan_files", Severity.ERROR,
                           f"{len(corrupt)} of {len(picked)} parsed scans are unreadable or hold "
                           f"non-finite points (first {seq.scan_paths[corrupt[0]].name})",
                           sequence=seq.name, path=seq.scan_dir, frames=seq.scan_ts_n[corrupt]))
    if ranges:
        q = np.median(np.array(ranges), axis=0)
        out.append(finding("scan_ranges", Severity.INFO,
                           f"range over {len(ranges)} parsed scans: median min {q[0]:.2f} m, "
                           f"median {q[1]:.2f} m, p99 {q[2]:.1f} m, max {q[3]:.1f} m",
                           sequence=seq.name, path=seq.scan_dir, count=len(ranges),
                           values={"range_median_m": float(q[1]), "range_p99_m": float(q[2])}))
    return out


def check_scan_ground(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """The ground plane of a few sampled scans, fitted as training will (the spec's RANSAC,
    prior height and ``[rectification] sensor_up``): the fitted sensor height and tilt (info);
    scans whose ground is only found with the other up axis (error: the spec's sensor_up is
    wrong for these files, and every scan would reach the network unlevelled, with its ground);
    no ground on most scans, or a height far from the spec's prior (warnings)."""
    if not len(seq.scan_paths) or ctx.config.ground_scans < 1:
        return []
    sound = np.flatnonzero(seq.sound_n)
    picked = sound[_sample(len(sound), False, ctx.config.ground_scans)]
    pre = preprocess_config_for(ctx.spec)
    other = next(up for up in UP_TURNS if up != pre.rectify.sensor_up)
    fits, flipped = [], 0
    for i in tqdm(picked, desc=f"ground {seq.name}", unit="scan", leave=False,
                  disable=not ctx.config.progress):
        plane = _ground_plane(ctx, seq.scan_paths[i], pre, pre.rectify.sensor_up)
        if plane is None:
            continue
        fits.append(plane)
        if not plane.ok:
            flipped += bool(getattr(_ground_plane(ctx, seq.scan_paths[i], pre, other), "ok",
                                    False))
    return _ground_findings(ctx, seq, fits, flipped)


def _ground_plane(ctx: CheckContext, path: Path, pre: PreprocessConfig, sensor_up: str
                  ) -> PlaneFit | None:
    """The plane the rectification would fit to one scan file read with ``sensor_up``."""
    try:
        scan = ctx.spec.read_scan(path)
        xyz_n3 = np.asarray(scan.points, dtype=np.float64)
        intensity_n = np.asarray(scan.intensity, dtype=np.float64) * pre.intensity_scale
        keep = filter_range(xyz_n3, pre.projection) & np.isfinite(intensity_n)
        keep &= np.isfinite(xyz_n3).all(axis=1)
        return estimate_ground_plane(turn_up(xyz_n3[keep], sensor_up)[1], pre.rectify,
                                     intensity_n[keep])
    except (FormatError, GeometryError, ValueError, OSError):  # check_scan_content names it
        return None


UP_WORDS = {"+z": "z up", "-z": "z down"}


def _ground_findings(ctx: CheckContext, seq: SequenceData, fits: list[PlaneFit],
                     flipped: int) -> list[Finding]:
    if not fits:
        return []
    spec, n = ctx.spec, len(fits)
    up, prior = spec.rectification.sensor_up, spec.rectification.sensor_height_m
    found = [f for f in fits if f.ok]
    where = dict(sequence=seq.name, path=seq.scan_dir)
    out = []
    if found:
        h = float(np.median([f.d for f in found]))
        tilt = float(np.median([f.tilt_deg for f in found]))
        out.append(finding("scan_ground", Severity.INFO,
                           f"ground plane on {len(found)} of {n} sampled scans (sensor_up "
                           f"{up}): sensor {h:.2f} m above it (prior {prior:g} m), tilt "
                           f"{tilt:.2f} deg", count=n, **where,
                           values={"ground_found_fraction": len(found) / n,
                                   "sensor_height_m": h, "tilt_deg": tilt}))
        if abs(h - prior) > ctx.config.max_height_offset_m:
            out.append(finding("scan_ground", Severity.WARNING,
                               f"the sensor is {h:.2f} m above the fitted ground, the spec's "
                               f"prior is {prior:g} m: set [rectification] sensor_height_m in "
                               f"{spec.source}", count=n, **where))
    if 2 * flipped > n:
        other = next(u for u in UP_TURNS if u != up)
        out.append(finding("scan_ground", Severity.ERROR,
                           f"{flipped} of {n} sampled scans have their ground only when read "
                           f"with sensor_up {other!r}: the files are stored {UP_WORDS[other]}, "
                           f"against sensor_up = {up!r} in [rectification] of {spec.source}",
                           count=n, **where))
    elif 2 * len(found) < n:
        out.append(finding("scan_ground", Severity.WARNING,
                           f"no ground plane on {n - len(found)} of {n} sampled scans (first: "
                           f"{next(f.reason for f in fits if not f.ok)}): they would reach the "
                           "network unlevelled and keep their ground", count=n, **where))
    return out
