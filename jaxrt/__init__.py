"""jaxrt: a functional raytracer in JAX for research and teaching.

The public API in one place::

    import jaxrt
    p = jaxrt.get_preset("cornell", 256, 256)
    image = jaxrt.render(p.scene, p.camera, p.settings)   # (H, W, 3) linear float32
    jaxrt.save_image("cornell.png", image)
"""

from ._xla import apply_xla_flags

apply_xla_flags()  # before anything starts JAX's backend

from . import accel, antialias, camera, geometry, integrators, materials, scene, shading, vec  # noqa: E402
from .camera import Camera, camera_rays, look_at, make_camera, move, move_light, primary_rays, rotate_yaw
from .antialias import AntiAliasing
from .accel import make_intersector
from .integrators import Stats
from .parallel import RenderInterrupted, render_tiles
from .render import compiled_count, render, render_image, render_pixels, render_points
from .settings import Settings, SettingsError
from .vec import V3
from .scene import Materials, PointLight, Scene, SceneError, Spheres, Triangles, make_material, make_scene
from .scenes import PRESETS, Preset, cornell_scene, get_preset
from .io import load_image, save_image
from .loaders import export_scene, load_scene
from . import diff  # noqa: E402  (after render: it builds on it)

__all__ = [
    "AntiAliasing", "Camera", "Materials", "PointLight", "PRESETS", "Preset", "RenderInterrupted", "Scene",
    "SceneError", "Settings", "SettingsError", "Spheres", "Stats", "Triangles", "V3", "accel", "antialias",
    "camera", "camera_rays", "compiled_count", "cornell_scene", "diff", "export_scene", "geometry", "get_preset",
    "integrators", "load_image", "load_scene", "look_at",
    "make_camera", "make_intersector", "make_material", "make_scene", "materials", "move", "move_light",
    "primary_rays", "render", "render_image", "render_pixels", "render_points", "render_tiles", "rotate_yaw",
    "save_image", "scene", "shading", "vec",
]
