"""Writing the same data twice gives byte-identical files, in every format (h5 included:
no HDF5 object timestamps), even when a second passes between the two writes."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from leader.data.formats import base, ground_truth_h5, hdl32e_pcap, nclt, oxford, pose_stats, splits
from leader.geometry import se3


def write_everything(root: Path) -> None:
    rng = np.random.default_rng(9)
    pts = rng.uniform(-90, 200, (500, 3))
    inten = rng.integers(0, 256, 500)
    ts = 1_547_215_350_181_028 + 50_000 * np.arange(20)
    poses = np.stack([se3.random_pose(rng, 100.0) for _ in ts])
    poses[:, 0, 3] += 5.7357e6
    nclt.write_velodyne_sync(root / "sync.bin", pts, inten, inten % 32)
    nclt.write_velodyne_hits(root / "hits.bin", [nclt.HitsPacket(7, base.Scan(pts, inten, None))])
    nclt.write_groundtruth_csv(root / "gt.csv", ts, poses)
    oxford.write_velodyne_bin(root / "ox.bin", pts, inten)
    oxford.write_velodyne_png(root / "ox.png", rng.uniform(0, 120, (32, 300)),
                              rng.integers(0, 256, (32, 300)), rng.uniform(0, 6.28, 300),
                              ts[0] + np.arange(300))
    firings = hdl32e_pcap.Firings(ts[0] + 46 * np.arange(300), np.linspace(0, 50, 300),
                                  rng.uniform(0, 120, (32, 300)),
                                  rng.integers(0, 256, (32, 300)).astype(np.uint8))
    hdl32e_pcap.write_pcap(root / "hdl32e.pcap", [hdl32e_pcap.encode_packets(firings)])
    oxford.write_timestamps(root / "velodyne_left.timestamps", ts)
    oxford.write_ins_csv(root / "ins.csv", ts, poses)
    ground_truth_h5.write_sgloc_h5(root / "sgloc.h5", ts, poses)
    ground_truth_h5.write_qeoxford_h5(root / "qe.h5", ts, poses)
    splits.write_split(root / "split.txt", ["a", "b"], commented_out={"a"})
    pose_stats.write_pose_stats(root / "stats.txt", pose_stats.compute_pose_stats([poses]))


def test_writers_are_byte_deterministic(tmp_path):
    write_everything(tmp_path / "a")
    time.sleep(1.1)  # HDF5 object timestamps have a 1 s resolution
    write_everything(tmp_path / "b")
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert len(names) == 12 and names == sorted(p.name for p in (tmp_path / "b").iterdir())
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
