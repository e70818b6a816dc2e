"""``leader check``: the registries of checks and the run over a dataset copy."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from leader.check.dataset_checks import check_pose_stats, check_test_distance, plan_sequences
from leader.check.findings import CheckReport, Finding, Severity, finding
from leader.check.inventory import CheckConfig, CheckContext, SequenceData, load_sequence
from leader.check.pose_checks import (
    check_motion,
    check_pose_rows,
    check_rotations,
    check_timestamps,
)
from leader.check.raw_checks import (
    check_raw_ground_truth,
    check_scan_timestamps_file,
    check_velodyne_hits,
)
from leader.check.scan_checks import (
    check_scan_content,
    check_scan_ground,
    check_scan_pairing,
    check_scan_sizes,
)
from leader.data.specs import DatasetSpec

SequenceCheck = Callable[[CheckContext, SequenceData], list[Finding]]
DatasetCheck = Callable[[CheckContext, list[SequenceData]], list[Finding]]

#: Checks run on every sequence, in this order.
SEQUENCE_CHECKS: dict[str, SequenceCheck] = {
    "pose_rows": check_pose_rows,
    "timestamps": check_timestamps,
    "rotations": check_rotations,
    "motion": check_motion,
    "scan_pairing": check_scan_pairing,
    "scan_sizes": check_scan_sizes,
    "scan_content": check_scan_content,
    "scan_ground": check_scan_ground,
    "scan_timestamps": check_scan_timestamps_file,
    "raw_ground_truth": check_raw_ground_truth,
    "velodyne_hits": check_velodyne_hits,
}

#: Checks run once over all sequences, after the sequence checks.
DATASET_CHECKS: dict[str, DatasetCheck] = {
    "pose_stats": check_pose_stats,
    "test_distance": check_test_distance,
}


def _track(seq: SequenceData) -> tuple[np.ndarray, np.ndarray]:
    """(timestamps, xyz) of the finite poses, for the trajectory plot."""
    gt = seq.ground_truth
    if gt is None:
        return np.empty(0, np.int64), np.empty((0, 3))
    return gt.timestamps_n[gt.finite_n], gt.poses_n44[gt.finite_n, :3, 3]


def run_check(spec: DatasetSpec, root: str | Path, config: CheckConfig | None = None
              ) -> CheckReport:
    """Every check of the registries on the dataset copy at ``root``."""
    config = config or CheckConfig()
    ctx = CheckContext(spec, Path(root), config)
    plan, findings = plan_sequences(ctx)
    if not plan:
        findings.append(finding("layout", Severity.ERROR, "no sequence to check", path=root))
    seqs = []
    bar = tqdm(plan.items(), desc="check", unit="sequence", disable=not config.progress)
    for name, split in bar:
        bar.set_postfix_str(name)
        seq, found = load_sequence(spec, ctx.root, name, split, config)
        findings += found
        for check in SEQUENCE_CHECKS.values():
            findings += check(ctx, seq)
        seqs.append(seq)
    for dataset_check in DATASET_CHECKS.values():
        findings += dataset_check(ctx, seqs)
    report = CheckReport(str(root), spec.name, dict(plan), findings, config.deep)
    report.tracks = {s.name: _track(s) for s in seqs}
    return report
