"""Checks over the whole dataset: the split files, the pose stats, and how far every test
frame lies from the training route."""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from leader.check.findings import Finding, Severity, finding
from leader.check.inventory import CheckContext, SequenceData
from leader.data.formats import pose_stats, splits
from leader.errors import FormatError

Split = Literal["train", "test"]
#: A test run with more than this fraction of its frames off the training route is an error
#: (a shifted or mis-registered run); fewer such frames are a warning (excursions, as on NCLT
#: 2012-05-26, which the paper excludes).
OFF_ROUTE_ERROR_FRACTION = 0.5


def plan_sequences(ctx: CheckContext) -> tuple[dict[str, Split], list[Finding]]:
    """The sequences to check and their split: those asked for, else the split files' active
    names (else the spec's); findings on the split files."""
    spec, out = ctx.spec, []
    plan: dict[str, Split] = {}
    for which in ("train", "test"):
        path = spec.split_path(ctx.root, which)
        names = list(spec.split(which))
        if not path.is_file():
            out.append(finding("splits", Severity.WARNING, f"{which} split file missing; "
                               "using the spec's sequences", path=path))
        else:
            try:
                names, commented = splits.read_split_all(path)
            except FormatError as exc:
                out.append(finding("splits", Severity.ERROR, str(exc), path=path))
                commented = []
            if commented:
                out.append(finding("splits", Severity.INFO, f"{which} split comments out "
                                   f"{commented} (not checked unless named)", path=path))
            foreign = [n for n in names if n not in spec.split(which)]
            if foreign:
                out.append(finding("splits", Severity.WARNING, f"{which} split lists sequences "
                                   f"the spec does not put in {which}: {foreign}", path=path))
        plan.update({n: which for n in names if n not in plan})
    if ctx.config.sequences:
        split_of = {n: s for s in ("train", "test") for n in spec.split(s)}
        unknown = [n for n in ctx.config.sequences if n not in split_of]
        if unknown:
            out.append(finding("splits", Severity.ERROR, f"sequences not in the spec "
                               f"{spec.name}: {unknown}"))
        plan = {n: split_of[n] for n in ctx.config.sequences if n in split_of}
    return plan, out


def check_pose_stats(ctx: CheckContext, seqs: list[SequenceData]) -> list[Finding]:
    """The pose-stats file: present, readable, and (when every training sequence of the spec
    was read) its mean equal to the mean training translation."""
    path = ctx.spec.pose_stats_path(ctx.root)
    if not path.is_file():
        return [finding("pose_stats", Severity.WARNING, "pose stats file missing", path=path)]
    try:
        stats = pose_stats.read_pose_stats(path)
    except FormatError as exc:
        return [finding("pose_stats", Severity.ERROR, str(exc), path=path)]
    train = {s.name: s.ground_truth for s in seqs if s.split == "train" and s.ground_truth}
    listed = _listed_training(ctx)
    if set(train) != listed:
        return [finding("pose_stats", Severity.INFO, "mean not verified: not every training "
                        f"sequence was read ({sorted(train)} of {sorted(listed)})", path=path)]
    t_n3 = np.concatenate([g.poses_n44[g.finite_n, :3, 3] for g in train.values()])
    diff = float(np.abs(t_n3.mean(axis=0) - stats.mean).max())
    severity = Severity.WARNING if diff > 0.01 else Severity.INFO
    return [finding("pose_stats", severity, f"mean differs from the training translations by "
                    f"{diff:.4f} m", path=path, values={"mean_difference_m": diff})]


def _listed_training(ctx: CheckContext) -> set[str]:
    """The training sequences the stats were computed from: the split file's, else the spec's."""
    path = ctx.spec.split_path(ctx.root, "train")
    try:
        return set(splits.read_split(path)) if path.is_file() else set(ctx.spec.train)
    except FormatError:
        return set(ctx.spec.train)


def _positions(seq: SequenceData) -> tuple[np.ndarray, np.ndarray]:
    gt = seq.ground_truth
    if gt is None:
        return np.empty(0, np.int64), np.empty((0, 3))
    ok = gt.finite_n
    return gt.timestamps_n[ok], gt.poses_n44[ok, :3, 3]


def distances_to_training(seqs: list[SequenceData]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per test sequence: (timestamps, distance of each frame to the nearest training pose)."""
    train = [_positions(s)[1] for s in seqs if s.split == "train"]
    if not train or not sum(len(t) for t in train):
        return {}
    tree = cKDTree(np.concatenate(train))
    out = {}
    for s in seqs:
        if s.split == "test":
            ts, xyz = _positions(s)
            out[s.name] = (ts, tree.query(xyz)[0] if len(xyz) else np.empty(0))
    return out


def check_test_distance(ctx: CheckContext, seqs: list[SequenceData]) -> list[Finding]:
    """Test frames farther than the threshold from every training pose (warning; error when
    most of a run is): the network cannot know a place it never saw."""
    limit = ctx.config.max_test_distance_m
    dists = distances_to_training(seqs)
    if not dists and any(s.split == "test" for s in seqs):
        return [finding("test_distance", Severity.WARNING, "no training pose was read: test "
                        "frames not compared with the training route")]
    out = []
    for name, (ts, d) in dists.items():
        if not len(d):
            continue
        far = d > limit
        out.append(finding("test_distance", Severity.INFO,
                           f"distance to the nearest training pose: median {np.median(d):.2f} m, "
                           f"max {d.max():.2f} m", sequence=name,
                           values={"test_distance_median_m": float(np.median(d)),
                                   "test_distance_max_m": float(d.max())}))
        if far.any():
            severity = (Severity.ERROR if far.mean() > OFF_ROUTE_ERROR_FRACTION
                        else Severity.WARNING)
            out.append(finding("test_distance", severity,
                               f"{far.sum()} of {len(d)} test frames are more than {limit:g} m "
                               f"from any training pose (up to {d.max():.1f} m)", sequence=name,
                               frames=ts[far]))
    return out
