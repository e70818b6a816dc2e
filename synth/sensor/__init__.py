"""The sensor: beam tables (``beams/*.json``), the spinning LiDAR model, ray casting, kernels.

:class:`synth.sensor.model.SensorModel` turns sensor poses and a ray caster on a
:class:`synth.world.scene.Scene` into scans. Imports only :mod:`synth.world`.
"""
