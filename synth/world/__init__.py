"""The world that is scanned: terrain, roads, buildings, objects, the city and its seasons.

Everything ends in a :class:`synth.world.scene.Scene` (one triangle soup with a semantic class
and an object id per triangle). Imports nothing else of ``synth``.
"""
