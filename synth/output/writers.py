"""Dataset writers: simulated scans and exact poses -> files of the NCLT, Oxford or native layout.

Every file goes through the format modules of :mod:`leader.data.formats` (the readers' own
conventions) and is written atomically, so an existing file is a complete one. A writer has
three levels (:class:`DatasetWriter`): per frame (scans), per sequence (ground truth) and per
dataset (splits, pose stats, extrinsics). Files:

* ``nclt``: ``<seq>/velodyne_sync/<utime>.bin`` (points in the z-down velodyne frame FLIP S,
  5 mm), ``<seq>/velodyne_hits.bin`` (the same points as packets, one per HDL-32E data packet:
  12 columns, stamped with the packet's first firing, as the NCLT devkit reads them),
  ``<seq>/groundtruth_<seq>.csv`` (sensor poses at every trajectory sample, ~100 Hz),
  ``<seq>/velodyne_left_False.h5`` (sensor poses at the scan timestamps), ``train_split.txt``,
  ``valid_split.txt``, ``NCLT_pose_stats.txt``; poses in the NED-like world FLIP city. Body =
  sensor (the spec's convention). Frames are those of :mod:`synth.motion.mounts`.
* ``oxford``: per lidar ``<seq>-radar-oxford-10k/<lidar>/<ts>.bin`` (planar float32, lidar
  frame L) and ``.png`` (raw columns: one per azimuth firing, ranges 2 mm), ``<lidar>.timestamps``;
  ``gps/ins.csv`` (INS poses, NED, UTM-sized, ~100 Hz), ``velodyne_left_False.h5`` (float64
  left-lidar poses) and QEOxford's ``velodyne_left_calibrateFalse.h5`` (float32);
  ``extrinsics/{velodyne_left,velodyne_right,ins}.txt``, split files, ``Oxford_pose_stats.txt``.
  Frames (L, V, NED) are those of :mod:`synth.motion.mounts`.
* ``pcap`` (any layout): ``<seq dir>/<sensor>.pcap``, every frame's revolution as HDL-32E
  data packets in Ethernet/IPv4/UDP frames (:mod:`synth.output.packets`).
* ``native``: ``native/<seq>/<sensor>/<ts>.npz`` with the simulator's truth per point (S-frame
  points, intensity, laser id, column, semantic class, object id, noise-free world hit point,
  time offset from the timestamp, measured and true range), and ``native/<seq>/poses.npz``
  (frame timestamps, every sensor's poses at them, the body trajectory, the mounts), all in the
  city frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from leader.data.formats import ground_truth_h5, hdl32e_pcap, nclt, oxford, pose_stats, splits
from leader.data.specs import DatasetSpec
from leader.errors import ConfigError
from synth.motion.mounts import (
    T_ned_city,
    nclt_points,
    nclt_sensor_poses,
    oxford_ins_poses,
    oxford_lidar_poses,
)
from synth.output.npz import write_npz
from synth.output.packets import hits_packets, scan_packets
from synth.output.presets import DatasetPreset
from synth.output.sequences import SequencePlan
from synth.output.streams import FrameStream
from synth.sensor.model import Scan, SensorModel, column_arrays


@dataclass(frozen=True)
class FrameScans:
    """The scans of one frame, by sensor name (points in each sensor's frame S)."""

    sequence: SequencePlan
    index: int
    time_us: int
    scans: dict[str, Scan]


@dataclass(frozen=True)
class WriterContext:
    root: Path
    preset: DatasetPreset
    spec: DatasetSpec
    model: SensorModel


class DatasetWriter(Protocol):
    def frame_files(self, seq: SequencePlan, k: int) -> list[Path]: ...

    def write_frame(self, frame: FrameScans) -> None: ...

    def write_sequence(self, seq: SequencePlan) -> None: ...

    def write_dataset(self, seqs: list[SequencePlan]) -> None: ...

    def finish_sequence(self, seq: SequencePlan) -> None:
        """After the frames: assemble sequence files from per-frame pieces (if all exist)."""


def _write_splits_and_stats(ctx: WriterContext, seqs: list[SequencePlan],
                            poses_of: Callable[[SequencePlan], np.ndarray]) -> None:
    """Split files of the sequences that exist and mean/std of the training translations."""
    spec = ctx.spec
    for which in ("train", "test"):
        splits.write_split(spec.split_path(ctx.root, which), [s.name for s in seqs
                                                                if s.split == which])
    train = [poses_of(s) for s in seqs if s.split == "train" and s.n_frames]
    if train:
        pose_stats.write_pose_stats(spec.pose_stats_path(ctx.root),
                                    pose_stats.compute_pose_stats(train))


# ----------------------------------------------------------------------------- nclt
class NcltWriter:
    """NCLT layout; the first mount is the Velodyne."""

    def __init__(self, ctx: WriterContext) -> None:
        if ctx.preset.layout != "nclt":
            raise ConfigError(f"format nclt: preset {ctx.preset.name} has the "
                              f"{ctx.preset.layout} layout")
        self.ctx, self.mount = ctx, ctx.preset.mounts[0]

    def hits(self, seq: SequencePlan) -> FrameStream:
        return FrameStream(self.ctx.spec.sequence_dir(self.ctx.root, seq.name)
                           / nclt.hits_path("", seq.name).name)

    def frame_files(self, seq: SequencePlan, k: int) -> list[Path]:
        t = int(seq.frame_times_us[k])
        return [self.ctx.spec.scan_path(self.ctx.root, seq.name, t),
                *self.hits(seq).frame_files(t)]

    def write_frame(self, frame: FrameScans) -> None:
        scan, t = frame.scans[self.mount.name], frame.time_us
        scan = replace(scan, points_n3=nclt_points(scan.points_n3))
        nclt.write_velodyne_sync(self.ctx.spec.scan_path(self.ctx.root, frame.sequence.name, t),
                                 scan.points_n3, scan.intensity_n, scan.laser_id_n)
        nclt.write_velodyne_hits(self.hits(frame.sequence).piece(t),
                                 hits_packets(scan, self.ctx.model, t))

    def finish_sequence(self, seq: SequencePlan) -> None:
        self.hits(seq).assemble(seq.frame_times_us.tolist())

    def write_sequence(self, seq: SequencePlan) -> None:
        spec, root, T_bs = self.ctx.spec, self.ctx.root, self.mount.T_body_sensor_44
        raw = spec.sequence_dir(root, seq.name) / spec.ground_truth.raw_file.format(
            sequence=seq.name)
        if not raw.is_file():
            nclt.write_groundtruth_csv(raw, seq.trajectory.times_us,
                                       nclt_sensor_poses(seq.sensor_trajectory(T_bs)))
        h5 = spec.ground_truth_path(root, seq.name)
        if not h5.is_file():
            ground_truth_h5.write_sgloc_h5(h5, seq.frame_times_us, self.poses(seq))

    def poses(self, seq: SequencePlan) -> np.ndarray:
        """Exact poses of the velodyne frame at the frame timestamps (NED-like world)."""
        return nclt_sensor_poses(seq.sensor_poses(self.mount.T_body_sensor_44))

    def write_dataset(self, seqs: list[SequencePlan]) -> None:
        _write_splits_and_stats(self.ctx, seqs, self.poses)


# ----------------------------------------------------------------------------- oxford
def oxford_png_fields(scan: Scan, model: SensorModel,
                      time_us: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(ranges (32, C), intensities (32, C), azimuths (C,), timestamps (C,)) of the png.

    Rows follow ``oxford.PNG_ROW_LASER_IDS``; the SDK angle of a column is a = pi/2 - azimuth
    of S (the SDK's x = sin(a) r cos(e), y = -cos(a) r cos(e) in L = FLIP S).
    """
    cols = column_arrays(scan, model, order="laser_id")
    rows = oxford.PNG_ROW_LASER_IDS.astype(np.int64)
    azimuth = np.mod(np.pi / 2 - cols.azimuth_c, 2 * np.pi)
    stamps = time_us + np.rint(model.column_time_c * 1e6).astype(np.int64)
    return cols.ranges_lc[rows], cols.intensity_lc[rows], azimuth, stamps


def oxford_points(scan: Scan) -> np.ndarray:
    """Points in the Oxford lidar frame L = FLIP S (z down)."""
    p = scan.points_n3
    return np.column_stack([p[:, 0], -p[:, 1], -p[:, 2]])


class OxfordWriter:
    """Oxford Radar RobotCar layout for every mount (velodyne_left first)."""

    def __init__(self, ctx: WriterContext) -> None:
        if ctx.preset.layout != "oxford":
            raise ConfigError(f"format oxford: preset {ctx.preset.name} has the "
                              f"{ctx.preset.layout} layout")
        self.ctx = ctx
        self.mounts = ctx.preset.mounts
        self.left = next((m for m in self.mounts if m.name == "velodyne_left"), None)
        if self.left is None:
            raise ConfigError(f"format oxford: preset {ctx.preset.name} has no velodyne_left")

    def _path(self, seq: str, t_us: int, sensor: str, ext: str) -> Path:
        return oxford.velodyne_scan_path(self.ctx.root, seq, t_us, sensor=sensor, ext=ext)

    def frame_files(self, seq: SequencePlan, k: int) -> list[Path]:
        t = int(seq.frame_times_us[k])
        return [self._path(seq.name, t, m.name, ext) for m in self.mounts
                for ext in (".bin", ".png")]

    def write_frame(self, frame: FrameScans) -> None:
        for m in self.mounts:
            scan = frame.scans[m.name]
            name, t = frame.sequence.name, frame.time_us
            oxford.write_velodyne_bin(self._path(name, t, m.name, ".bin"), oxford_points(scan),
                                      scan.intensity_n.astype(np.float64))
            oxford.write_velodyne_png(self._path(name, t, m.name, ".png"),
                                      *oxford_png_fields(scan, self.ctx.model, t))

    def write_sequence(self, seq: SequencePlan) -> None:
        root, spec = self.ctx.root, self.ctx.spec
        for m in self.mounts:
            path = oxford.timestamps_path(root, seq.name, m.name)
            if not path.is_file():
                oxford.write_timestamps(path, seq.frame_times_us)
        ins = oxford.ins_path(root, seq.name)
        if not ins.is_file():
            oxford.write_ins_csv(ins, seq.trajectory.times_us,
                                 oxford_ins_poses(seq.trajectory.poses_n44))
        poses = self.left_poses(seq)
        h5 = spec.ground_truth_path(root, seq.name)
        if not h5.is_file():
            ground_truth_h5.write_sgloc_h5(h5, seq.frame_times_us, poses)
        qe = h5.parent / ground_truth_h5.QEOXFORD_FILENAME
        if not qe.is_file():
            ground_truth_h5.write_qeoxford_h5(qe, seq.frame_times_us, poses)

    def left_poses(self, seq: SequencePlan) -> np.ndarray:
        """Exact NED poses of the left lidar frame L at the frame timestamps."""
        return oxford_lidar_poses(seq.sensor_poses(self.left.T_body_sensor_44))

    def write_dataset(self, seqs: list[SequencePlan]) -> None:
        for name in ("velodyne_left", "velodyne_right", "ins"):
            oxford.write_extrinsics(oxford.extrinsics_path(self.ctx.root, name),
                                    oxford.EXTRINSICS_XYZRPY[name])
        _write_splits_and_stats(self.ctx, seqs, self.left_poses)

    def finish_sequence(self, seq: SequencePlan) -> None:
        del seq  # every file is complete when written


# ----------------------------------------------------------------------------- pcap
class PcapWriter:
    """HDL-32E data packets of every mount, one pcap per sequence and sensor (any layout)."""

    def __init__(self, ctx: WriterContext) -> None:
        self.ctx = ctx

    def stream(self, seq: SequencePlan, sensor: str) -> FrameStream:
        path = self.ctx.spec.sequence_dir(self.ctx.root, seq.name) / f"{sensor}.pcap"
        return FrameStream(path, hdl32e_pcap.pcap_header())

    def frame_files(self, seq: SequencePlan, k: int) -> list[Path]:
        t = int(seq.frame_times_us[k])
        return [p for m in self.ctx.preset.mounts for p in self.stream(seq, m.name).frame_files(t)]

    def write_frame(self, frame: FrameScans) -> None:
        for m in self.ctx.preset.mounts:
            packets = scan_packets(frame.scans[m.name], self.ctx.model, frame.time_us)
            hdl32e_pcap.write_pcap(self.stream(frame.sequence, m.name).piece(frame.time_us),
                                   [packets])

    def write_sequence(self, seq: SequencePlan) -> None:
        del seq  # the packets are the frames'

    def write_dataset(self, seqs: list[SequencePlan]) -> None:
        del seqs

    def finish_sequence(self, seq: SequencePlan) -> None:
        for m in self.ctx.preset.mounts:
            self.stream(seq, m.name).assemble(seq.frame_times_us.tolist())


# ----------------------------------------------------------------------------- native
class NativeWriter:
    """The simulator's full per-point truth, for tests and debugging (any preset)."""

    def __init__(self, ctx: WriterContext) -> None:
        self.ctx = ctx

    def _dir(self, seq: str) -> Path:
        return self.ctx.root / "native" / seq

    def frame_files(self, seq: SequencePlan, k: int) -> list[Path]:
        t = int(seq.frame_times_us[k])
        return [self._dir(seq.name) / m.name / f"{t}.npz" for m in self.ctx.preset.mounts]

    def write_frame(self, frame: FrameScans) -> None:
        paths = self.frame_files(frame.sequence, frame.index)
        for m, path in zip(self.ctx.preset.mounts, paths, strict=True):
            s = frame.scans[m.name]
            write_npz(path, {
                "points_n3": s.points_n3, "intensity_n": s.intensity_n,
                "laser_id_n": s.laser_id_n, "column_n": s.column_n,
                "semantic_n": s.semantic_n, "object_id_n": s.object_id_n,
                "hit_world_n3": s.hit_world_n3, "time_offset_n": s.time_offset_n,
                "range_n": s.range_n, "true_range_n": s.true_range_n,
                "tri_id_n": s.tri_id_n, "T_world_sensor_44": s.T_ref_44})

    def write_sequence(self, seq: SequencePlan) -> None:
        path = self._dir(seq.name) / "poses.npz"
        if path.is_file():
            return
        arrays: dict[str, np.ndarray] = {"frame_times_us": seq.frame_times_us,
                                         "trajectory_times_us": seq.trajectory.times_us,
                                         "T_world_body_n44": seq.trajectory.poses_n44}
        for m in self.ctx.preset.mounts:
            arrays[f"T_body_{m.name}_44"] = m.T_body_sensor_44
            arrays[f"T_world_{m.name}_n44"] = seq.sensor_poses(m.T_body_sensor_44)
        if self.ctx.preset.layout == "oxford":
            arrays["T_ned_city_44"] = T_ned_city()
        write_npz(path, arrays)

    def write_dataset(self, seqs: list[SequencePlan]) -> None:
        del seqs  # nothing dataset-wide: the split files belong to the layout's format

    def finish_sequence(self, seq: SequencePlan) -> None:
        del seq


WRITERS: dict[str, Callable[[WriterContext], DatasetWriter]] = {
    "nclt": NcltWriter,
    "oxford": OxfordWriter,
    "native": NativeWriter,
    "pcap": PcapWriter,
}


def make_writers(formats: tuple[str, ...], ctx: WriterContext) -> list[DatasetWriter]:
    unknown = [f for f in formats if f not in WRITERS]
    if unknown or not formats:
        raise ConfigError(f"format: expected one or more of {sorted(WRITERS)}, got "
                          f"{list(formats)}")
    return [WRITERS[f](ctx) for f in formats]
