"""What is written: dataset presets, the sequences of a dataset, the format writers, the
sensor's packets (pcap, velodyne_hits) and their per-frame streams, previews and the
generation driver (:func:`synth.output.generate.generate`).

Imports :mod:`synth.world`, :mod:`synth.sensor` and :mod:`synth.motion`; nothing below imports
it.
"""
