"""Checks of a sequence's side files: the Oxford scan timestamps list, the raw pose file
(NCLT groundtruth CSV, Oxford INS) and NCLT's velodyne_hits.bin packet stream.

The raw pose file and the packet stream are large: without ``deep`` only their presence and
size are checked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from leader.check.findings import Finding, Severity, finding
from leader.check.inventory import CheckContext, SequenceData
from leader.data.formats import nclt, oxford
from leader.errors import FormatError

HITS_FILE = "velodyne_hits.bin"


def check_scan_timestamps_file(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """Oxford ``<sensor>.timestamps``: readable, listing every posed frame and every scan."""
    name = ctx.spec.layout.scan_timestamps_file
    if not name or not seq.directory.is_dir():
        return []
    path = seq.directory / name.format(sequence=seq.name)
    if not path.is_file():
        return [finding("scan_timestamps", Severity.WARNING, "scan timestamps file missing",
                        sequence=seq.name, path=path)]
    try:
        listed = oxford.read_timestamps(path)[0]
    except FormatError as exc:
        return [finding("scan_timestamps", Severity.ERROR, str(exc), sequence=seq.name,
                        path=path)]
    out = []
    gt = seq.ground_truth
    for what, ts in (("posed frames", gt.timestamps_n if gt else np.empty(0, np.int64)),
                     ("scan files", seq.scan_ts_n)):
        absent = ts[~np.isin(ts, listed)]
        if absent.size:
            out.append(finding("scan_timestamps", Severity.WARNING,
                               f"{absent.size} {what} are not listed in {path.name}",
                               sequence=seq.name, path=path, frames=absent))
    return out


def _read_raw_poses(raw_format: str, path: Path) -> tuple[int, int]:
    """(rows kept, rows with NaN) of a raw pose file; FormatError when unreadable."""
    if raw_format == "nclt_csv":
        gt = nclt.read_groundtruth_csv(path)
        return len(gt.utimes), gt.n_nan_rows
    if raw_format == "oxford_ins_csv":
        return len(oxford.read_ins_csv(path).timestamps), 0
    raise FormatError(f"{path}: no raw reader for format {raw_format!r}")


def check_raw_ground_truth(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """The raw pose file of the spec (optional): empty (error); with ``deep``, unreadable
    (error) or rows with NaN (warning: real NCLT files have some; the loaders drop them)."""
    gt_spec = ctx.spec.ground_truth
    if not gt_spec.raw_file or not seq.directory.is_dir():
        return []
    path = seq.directory / gt_spec.raw_file.format(sequence=seq.name)
    if not path.is_file():
        return [finding("raw_ground_truth", Severity.INFO, "raw pose file not present "
                        "(optional)", sequence=seq.name, path=path)]
    if path.stat().st_size == 0:
        return [finding("raw_ground_truth", Severity.ERROR, "raw pose file is zero-length",
                        sequence=seq.name, path=path)]
    if not ctx.config.deep:
        return []
    try:
        rows, nan_rows = _read_raw_poses(gt_spec.raw_format, path)
    except FormatError as exc:
        return [finding("raw_ground_truth", Severity.ERROR, str(exc), sequence=seq.name,
                        path=path)]
    out = [finding("raw_ground_truth", Severity.INFO, f"{rows} raw poses", sequence=seq.name,
                   path=path, count=rows)]
    if nan_rows:
        out.append(finding("raw_ground_truth", Severity.WARNING,
                           f"{nan_rows} raw pose rows hold NaN (dropped by the reader)",
                           sequence=seq.name, path=path, count=nan_rows))
    return out


def hits_packet_times(path: Path) -> np.ndarray:
    """utimes of every packet of a velodyne_hits.bin, reading headers only (bodies skipped)."""
    utimes = []
    size = path.stat().st_size
    with open(path, "rb") as handle:
        offset = 0
        while offset < size:
            header = handle.read(nclt.HITS_HEADER.size)
            if len(header) < nclt.HITS_HEADER.size:
                raise FormatError(f"{path}: packet header at byte {offset}: expected "
                                  f"{nclt.HITS_HEADER.size} bytes, got {len(header)}")
            *magic, n_hits, utime = nclt.HITS_HEADER.unpack(header)
            if any(m != nclt.HITS_MAGIC for m in magic):
                raise FormatError(f"{path}: packet magic at byte {offset}: expected four "
                                  f"uint16 = {nclt.HITS_MAGIC}, got {magic}")
            offset += nclt.HITS_HEADER.size + n_hits * nclt.RECORD_DTYPE.itemsize
            if offset > size:
                raise FormatError(f"{path}: packet at byte {offset}: expected {n_hits} hits, "
                                  "file ends first (truncated)")
            handle.seek(offset)
            utimes.append(utime)
    return np.asarray(utimes, dtype=np.int64)


def check_velodyne_hits(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """NCLT velodyne_hits.bin (``deep`` only): readable, and covering the time of the
    velodyne_sync scans; its packet count per scan (info)."""
    path = seq.directory / HITS_FILE
    if ctx.spec.layout.format != "nclt" or not ctx.config.deep or not path.is_file():
        return []
    try:
        t = hits_packet_times(path)
    except FormatError as exc:
        return [finding("velodyne_hits", Severity.ERROR, str(exc), sequence=seq.name,
                        path=path)]
    scans = seq.scan_ts_n
    per_scan = len(t) / max(len(scans), 1)
    out = [finding("velodyne_hits", Severity.INFO, f"{len(t)} packets, {per_scan:.1f} per "
                   "velodyne_sync scan", sequence=seq.name, path=path, count=len(t),
                   values={"packets": len(t), "packets_per_scan": per_scan})]
    if len(t) and scans.size:
        outside = scans[(scans < t.min()) | (scans > t.max())]
        if outside.size:
            out.append(finding("velodyne_hits", Severity.WARNING,
                               f"{outside.size} velodyne_sync scans lie outside the packet "
                               "time range of velodyne_hits.bin", sequence=seq.name, path=path,
                               frames=outside))
    return out
