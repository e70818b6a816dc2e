"""Dataset file formats, read AND write: the synthetic world writes through the same code the
loaders read with, so every convention lives in exactly one place.

One module per family: ``nclt`` (velodyne_sync, velodyne_hits, groundtruth CSV), ``oxford``
(Velodyne .bin/.png, timestamps, INS, extrinsics), ``ground_truth_h5`` (SGLoc/QEOxford h5),
``splits`` and ``pose_stats`` (SGLoc text files), ``timeline`` (pairing scans with poses),
``hdl32e`` (sensor constants), ``hdl32e_pcap`` (the sensor's UDP data packets in pcap files),
``png`` (deterministic PNG encoding), ``base`` (shared pieces).
The names used by ``datasets/*.toml`` map to functions in ``registry``.
"""
