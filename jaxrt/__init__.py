"""jaxrt: a functional raytracer in JAX for research and teaching.

The public API in one place::

    import jaxrt
    p = jaxrt.get_preset("cornell", 256, 256)
    image = jaxrt.render(p.scene, p.camera, p.settings)   # (H, W, 3) linear float32
    jaxrt.save_image("cornell.png", image)
"""

from ._xla import apply_xla_flags

apply_xla_flags()  # before anything starts JAX's backend

from . import antialias, camera, geometry, scene, shading, vec  # noqa: E402
from .camera import Camera, look_at, make_camera, move, move_light, primary_rays, rotate_yaw
from .antialias import AntiAliasing
from .render import RenderInterrupted, Settings, render, render_image, render_pixels, render_tiles
from .scene import Materials, PointLight, Scene, SceneError, Spheres, Triangles, make_material, make_scene
from .scenes import PRESETS, Preset, cornell_scene, get_preset
from .io import load_image, save_image

__all__ = [
    "AntiAliasing", "Camera", "Materials", "PointLight", "PRESETS", "Preset", "Scene", "SceneError", "Settings",
    "Spheres", "Triangles", "camera", "cornell_scene", "geometry", "get_preset", "load_image",
    "look_at", "make_camera", "make_material", "make_scene", "move", "move_light", "primary_rays",
    "RenderInterrupted", "antialias", "render", "render_image", "render_pixels", "render_tiles", "rotate_yaw", "save_image", "scene",
    "shading", "vec",
]
