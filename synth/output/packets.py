"""A simulated scan as the sensor's own packets: HDL-32E data packets and NCLT hits packets.

Both group the columns of a revolution 12 at a time, as the HDL-32E sends them (one block per
firing sequence); a packet's time is its first column's firing time (the frame's timestamp plus
the column time, in whole microseconds). Packet azimuths are those of the manual's frame, which
is the sensor frame S: a = 90 deg - (azimuth of S, counter-clockwise from +x), clockwise from
+y. Points decode relative to the firing centre (``SensorParams.beam_origin`` in S).

Accuracy of a standard decode (azimuths interpolated over 46.08 us blocks): NCLT's 2170
columns at 10 Hz are 46.083 us apart, so the interpolation matches the simulated firing times
to 1e-6 deg and the error is the 0.01 deg rounding of block azimuths; the Oxford presets' 1125
columns at 20 Hz are 44.44 us apart (a real head fires every 46.08 us), which adds up to
0.009 deg for the last laser.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
from tqdm import tqdm

from leader.data.formats import hdl32e_pcap, nclt
from leader.data.formats.base import I64
from leader.data.formats.base import Scan as PointScan
from leader.errors import ConfigError
from synth.motion.mounts import nclt_points
from synth.sensor.model import Scan, SensorModel, column_arrays

BLOCKS = hdl32e_pcap.BLOCKS_PER_PACKET


def column_times_us(model: SensorModel, time_us: int) -> I64:
    """Absolute microseconds of every column's first firing."""
    return time_us + np.rint(model.column_time_c * 1e6).astype(np.int64)


def scan_firings(scan: Scan, model: SensorModel, time_us: int) -> hdl32e_pcap.Firings:
    """The firing sequences of a simulated revolution (32 lasers, the HDL-32E table)."""
    if model.table.n_lasers != 32 or model.table.rotation != "cw":
        raise ConfigError(f"format pcap: the HDL-32E packet layout needs a clockwise 32-laser "
                          f"sensor, got {model.table.name!r}")
    cols = column_arrays(scan, model, order="laser_id")
    azimuth_deg = np.mod(90.0 - np.degrees(model.column_azimuth_c), 360.0)
    return hdl32e_pcap.Firings(column_times_us(model, time_us), azimuth_deg, cols.ranges_lc,
                               cols.intensity_lc)


def scan_packets(scan: Scan, model: SensorModel, time_us: int) -> hdl32e_pcap.PacketStream:
    """The data packets of a simulated revolution."""
    return hdl32e_pcap.encode_packets(scan_firings(scan, model, time_us))


def hits_packets(scan: Scan, model: SensorModel, time_us: int) -> list[nclt.HitsPacket]:
    """NCLT velodyne_hits packets of a revolution: the returns of each data packet (in scan
    order: column, then firing order), stamped with the packet's time; empty ones included."""
    n_packets = -(-model.columns // BLOCKS)
    bounds = np.searchsorted(scan.column_n, np.arange(n_packets + 1) * BLOCKS)
    times = column_times_us(model, time_us)[::BLOCKS]
    return [nclt.HitsPacket(int(times[p]), PointScan(scan.points_n3[a:b], scan.intensity_n[a:b],
                                                     scan.laser_id_n[a:b]))
            for p, (a, b) in enumerate(itertools.pairwise(bounds))]


def rebuild_sync_scans(pcap: Path, out: Path, cut_deg: float | None = None,
                       progress: bool = True) -> list[Path]:
    """``<out>/velodyne_sync/<utime>.bin`` (z-down, as NCLT's; ``synth.motion.mounts``) for
    every revolution of an HDL-32E pcap (split by
    :func:`leader.data.formats.hdl32e_pcap.split_revolutions`; revolutions without returns are
    skipped), named by their first firing; existing files are kept (resume)."""
    firings = hdl32e_pcap.decode_packets(hdl32e_pcap.read_pcap(pcap))
    paths = []
    for span in tqdm(hdl32e_pcap.split_revolutions(firings, cut_deg), desc=Path(pcap).name,
                     unit="scan", disable=not progress):
        revolution = firings.columns(span)
        if not (revolution.distance_m_lc > 0).any():
            continue
        path = Path(out) / "velodyne_sync" / f"{int(revolution.time_us_c[0])}.bin"
        if not path.is_file():
            points = hdl32e_pcap.firing_points(revolution)
            nclt.write_velodyne_sync(path, nclt_points(points.points), points.intensity,
                                     points.laser_id)
        paths.append(path)
    return paths
