"""How the sensor moves: routes and paths on the road graph, the MuJoCo platform that drives
them, trajectories (poses over time), planned runs, and the sensor mounts and layout frames.

Imports only :mod:`synth.world`.
"""
