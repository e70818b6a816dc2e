"""What is written: dataset presets, the sequences of a dataset, the format writers, previews
and the generation driver (:func:`synth.output.generate.generate`).

Imports :mod:`synth.world`, :mod:`synth.sensor` and :mod:`synth.motion`; nothing below imports
it.
"""
