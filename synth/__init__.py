"""The synthetic LiDAR world, one subpackage per stage of the simulation.

* :mod:`synth.world`: what is scanned: terrain, roads, buildings, objects, the city, its
  seasons, and the triangle scene they merge into;
* :mod:`synth.sensor`: how it is scanned: beam tables, the spinning sensor model, ray casting
  and its compiled kernels;
* :mod:`synth.motion`: how the sensor moves: routes and paths on the road graph, the MuJoCo
  platform, trajectories, planned runs, and where the sensors are mounted;
* :mod:`synth.output`: what is written: dataset presets, the sequences of a dataset, the format
  writers, the sensor's packets (pcap, velodyne_hits), previews and the generation driver;
* :mod:`synth.cli`: the ``leader synth`` commands.

Imports run one way: ``world`` imports nothing else of ``synth``; ``sensor`` and ``motion``
import ``world`` (not each other); ``output`` imports all three; ``cli`` imports ``output``
(``tests/test_synth_layout.py`` checks it). In ``leader/`` only the application layer
(``leader/cli.py``, ``leader/demo.py``) imports ``synth``.
"""
