"""Checks of a sequence's scan files: pairing with the poses, sizes, content statistics.

Sizes are judged from ``stat`` alone (a truncated NCLT or Oxford .bin is not a whole number of
records); content is parsed on a sample of the scans, or on all of them with ``deep``.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from leader.check.findings import Finding, Severity, finding
from leader.check.inventory import SCAN_RECORD_BYTES, CheckContext, SequenceData
from leader.errors import FormatError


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
    j = np.clip(np.searchsorted(poses, scans), 1, max(poses.size - 1, 1))
    gap_s = np.minimum(np.abs(poses[j] - scans), np.abs(scans - poses[j - 1])) / 1e6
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
