"""Scene files: Mitsuba 3 XML and ``load_dict``-style dicts in, Mitsuba 3 XML out.

:func:`load_scene` reads a documented subset of Mitsuba 3's scene format
(``docs/scene-files.md``) into a :class:`jaxrt.Preset` (scene, camera,
settings); :func:`export_scene` writes any jaxrt scene as a Mitsuba 3 file
that Mitsuba itself loads, with jaxrt's own facts (the report's ambient term,
shading model and settings) as ``<default name="jaxrt_...">`` parameters,
which Mitsuba accepts and ignores, so the file is both at once: export then
load gives back the same scene arrays.
"""

from .export import export_scene
from .mitsuba import SceneFileError, load_scene

__all__ = ["SceneFileError", "export_scene", "load_scene"]
