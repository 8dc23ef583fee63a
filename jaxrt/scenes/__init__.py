"""Preset scenes: the course Cornell box and one preset per report figure.

Each preset is a function returning a :class:`Preset` (scene, camera,
settings) for a given image size; ``PRESETS`` maps names to them and
``jaxrt scenes`` lists them with their one-line descriptions.
"""

from ._presets import (PRESETS, Preset, at_time, cornell_scene, default_size, final_scene, get_preset,
                       small_area_light, water_scene)

__all__ = ["PRESETS", "Preset", "at_time", "cornell_scene", "default_size", "final_scene", "get_preset",
           "small_area_light", "water_scene"]
