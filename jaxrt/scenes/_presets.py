"""Presets, one per report figure (``figNN``), plus ``cornell``, the default scene.

Choices the report leaves open are made here and documented in
``docs/scenes.md``: the camera and light steps of figs. 3-12 and the spheres
of fig. 15.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import camera as cam
from ..settings import Settings
from ..scene import Scene, SceneError, make_material, make_scene
import jax.numpy as jnp

from ..lights import AreaLight, with_grid
from ..scene import PointLight
from .cornell import (
    AMBIENT, COLOURS, LIGHT_DROP, LIGHT_POSITION, LIGHT_POWER, OPENING_SIDE, SURFACES, ceiling_with_opening,
    cornell_triangles, light_fixture, opening_bounds, room_extension,
)


@dataclass(frozen=True)
class Preset:
    """A ready-to-render figure: ``scene``, ``camera``, ``settings`` and what it shows."""

    name: str
    description: str
    scene: Scene
    camera: cam.Camera
    settings: Settings


#: The spheres added in fig. 15 (the report gives no positions): one resting on
#: the floor at the front left, one sunk half into the right wall, the layout
#: the report's later figures describe ("the sphere in the bottom left", "the
#: right sphere in the wall").
SPHERES = (
    dict(name="floor sphere", center=(-0.55, 0.7, -0.55), radius=0.3, colour="white"),
    dict(name="wall sphere", center=(0.95, -0.1, 0.35), radius=0.35, colour="cyan"),
)


def cornell_scene(
    *,
    white: bool = False,
    ambient=AMBIENT,
    spheres: bool = False,
    light_position=LIGHT_POSITION,
    light_power=LIGHT_POWER,
    materials: dict | None = None,
    colours: dict | None = None,
    void=(0.0, 0.0, 0.0),
    area_light: tuple[int, int, bool] | None = None,
    closed: bool = False,
    meshes=(),
) -> Scene:
    """The course Cornell box (30 triangles), optionally all-white and with the fig. 15 spheres.

    ``materials`` maps a surface name (``"tall block"``, ``"floor sphere"``,
    ``"walls"`` for every room surface, ...) to a :func:`make_material` row that
    replaces its diffuse default; ``colours`` maps colour names to new linear
    RGB values. ``area_light = (nx, ny, jittered)`` opens the ceiling (§11)
    and lights the box through the opening with an ``nx x ny`` grid of the
    lab's total power. ``closed`` is §12's final room: walls, floor and
    ceiling extended past the camera and a front wall behind it, and a light
    fixture hanging around the opening. ``meshes`` are ``(mesh, material)``
    pairs (a :class:`jaxrt.meshes.Mesh` in the box's world units, a
    :func:`make_material` row) added to the box.
    """
    palette = dict(COLOURS, **(colours or {}))
    overrides = dict(materials or {})
    room = {"floor", "left wall", "right wall", "ceiling", "back wall", "front wall"}
    walls = overrides.pop("walls", None)  # one material for every room surface, in its own colour
    known = {s for s, _ in SURFACES} | room | {s["name"] for s in SPHERES}
    unknown = set(overrides) - known
    if unknown:
        raise SceneError(f"materials: unknown surface {sorted(unknown)[0]!r}; use one of walls, {', '.join(sorted(known))}")

    rows: list[dict] = []
    row_of: dict[str, int] = {}

    def material_id(surface: str, colour: str) -> int:
        if surface not in row_of:
            albedo = (1.0, 1.0, 1.0) if white else palette[colour]
            material = overrides.get(surface, make_material("diffuse", albedo))
            if walls is not None and surface in room and surface not in overrides:
                material = dict(walls, albedo=albedo)
            row_of[surface] = len(rows)
            rows.append(material)
        return row_of[surface]

    colour_of = dict(SURFACES)
    tris, names = cornell_triangles()
    groups = [(t, n) for t, n in zip(tris, names) if not (area_light is not None and n == "ceiling")]
    if area_light is not None:
        ceiling, emitter = ceiling_with_opening()
        groups += [(t, "ceiling") for t in ceiling]
        if closed:
            groups += [(t, "fixture") for t in light_fixture()]
            colour_of["fixture"] = "white"
        groups += [(t, "light") for t in emitter]
        rows_light = make_material("emitter", (1.0, 1.0, 1.0), radiance=opening_radiance(light_power))
        overrides.setdefault("light", rows_light)
        colour_of["light"] = "white"
    if closed:
        for name, t in room_extension():
            groups.append((t, name))
        colour_of["front wall"] = "white"
    tri_mat = [material_id(n, colour_of[n]) for _, n in groups]
    tris = np.asarray([t for t, _ in groups])

    centers = radii = sph_mat = None
    if spheres:
        centers = [s["center"] for s in SPHERES]
        radii = [s["radius"] for s in SPHERES]
        sph_mat = np.asarray([material_id(s["name"], s["colour"]) for s in SPHERES])
    mesh_rows = []
    for mesh, material in meshes:
        mesh_rows.append((mesh, len(rows)))
        rows.append(material)
    scene = make_scene(
        triangles=tris,
        triangle_material=tri_mat,
        meshes=mesh_rows,
        spheres_center=centers,
        spheres_radius=radii,
        spheres_material=sph_mat,
        materials=rows,
        light_position=light_position,
        light_power=light_power,
        ambient=ambient,
        void=void,
    )
    if area_light is None:
        return scene
    nx, ny, jittered = area_light
    x0, x1, z0, z1 = opening_bounds()
    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    light = AreaLight(
        corner=f32([x0, -1.0 + LIGHT_DROP, z0]), edge_u=f32([x1 - x0, 0.0, 0.0]),
        edge_v=f32([0.0, 0.0, z1 - z0]), power=f32(light_power), nx=1, ny=1,
    )
    light = with_grid(light, nx, ny, jittered)
    return scene.replace(area_light=light, light=PointLight(light.centre, light.power))


def opening_radiance(power=LIGHT_POWER, side: float = OPENING_SIDE) -> tuple[float, float, float]:
    """Radiance of the physical model's Lambertian light in the ceiling opening that emits the
    report's power ``P`` into the room: a one-sided Lambertian square of area ``A``
    emits ``pi A L``, so ``L = P / (pi A)`` (about 40.1 for the lab's ``P = 14``)."""
    return tuple(float(p) / (np.pi * side * side) for p in power)


#: The physical model's path tracer as the course box's preset uses it:
#: Mitsuba's ``path`` with max depth 8 (docs/path-tracing.md).
PATH = Settings(integrator="path", model="physical", spp=64, max_depth=8)


# Camera steps for figs. 3-6 and light steps for figs. 8-9, 11-12 (world units,
# radians): a few presses of the report's keys.
BACKWARD = 1.0
FORWARD = 1.5
TURN = 0.3
LIGHT_DOWN = 0.5
LIGHT_FORWARD = 0.7

FLAT = Settings(shading="flat", shadows=False)
DIRECT = Settings(shading="direct", shadows=False)
SHADOWS = Settings(shading="direct", shadows=True)
NO_AMBIENT = (0.0, 0.0, 0.0)


def _light(down=0.0, forward=0.0):
    return (LIGHT_POSITION[0], LIGHT_POSITION[1] + down, LIGHT_POSITION[2] + forward)


_FIGURES: dict[str, tuple[str, Callable, tuple[int, int]]] = {}


def _figure(name: str, description: str, size: tuple[int, int] = (500, 500)):
    """Register a preset; ``size`` is its default image size (the report's)."""

    def register(fn):
        _FIGURES[name] = (description, fn, size)
        return fn

    return register


@_figure("cornell", "the default scene: course Cornell box, shadows and ambient (as fig 14)")
def _cornell(c):
    return cornell_scene(), c, SHADOWS


@_figure("cornell-path", "the course box lit by a Lambertian area light in its ceiling opening: "
                        "path tracing, physical model, 64 spp")
def _cornell_path(c):
    return cornell_scene(area_light=(1, 1, False)), c, PATH


@_figure("fig02", "closest-triangle colour, no lighting (report 2)")
def _fig02(c):
    return cornell_scene(), c, FLAT


@_figure("fig03", f"camera moved backward by {BACKWARD} (report 3)")
def _fig03(c):
    return cornell_scene(), cam.move(c, forward=-BACKWARD), FLAT


@_figure("fig04", f"camera turned right {TURN} rad and moved right 0.4 (report 3)")
def _fig04(c):
    return cornell_scene(), cam.move(cam.rotate_yaw(c, TURN), right=0.4), FLAT


@_figure("fig05", f"camera moved left 0.3 and forward 1.0, turned left {TURN} rad (report 3)")
def _fig05(c):
    return cornell_scene(), cam.rotate_yaw(cam.move(c, right=-0.3, forward=1.0), -TURN), FLAT


@_figure("fig06", f"camera moved forward by {FORWARD} (report 3)")
def _fig06(c):
    return cornell_scene(), cam.move(c, forward=FORWARD), FLAT


@_figure("fig07", "direct light D on white surfaces, no shadows (report 4.1)")
def _fig07(c):
    return cornell_scene(white=True, ambient=NO_AMBIENT), c, DIRECT


@_figure("fig08", f"as fig07, light moved down by {LIGHT_DOWN} (report 4.1)")
def _fig08(c):
    return cornell_scene(white=True, ambient=NO_AMBIENT, light_position=_light(down=LIGHT_DOWN)), c, DIRECT


@_figure("fig09", f"as fig07, light moved forward by {LIGHT_FORWARD} (report 4.1)")
def _fig09(c):
    return cornell_scene(white=True, ambient=NO_AMBIENT, light_position=_light(forward=LIGHT_FORWARD)), c, DIRECT


@_figure("fig10", "direct light times surface colour, no shadows (report 4.1)")
def _fig10(c):
    return cornell_scene(ambient=NO_AMBIENT), c, DIRECT


@_figure("fig11", f"as fig10, light moved down by {LIGHT_DOWN} (report 4.1)")
def _fig11(c):
    return cornell_scene(ambient=NO_AMBIENT, light_position=_light(down=LIGHT_DOWN)), c, DIRECT


@_figure("fig12", f"as fig10, light moved forward by {LIGHT_FORWARD} (report 4.1)")
def _fig12(c):
    return cornell_scene(ambient=NO_AMBIENT, light_position=_light(forward=LIGHT_FORWARD)), c, DIRECT


@_figure("fig13", "hard shadows from the point light, no ambient (report 4.2)")
def _fig13(c):
    return cornell_scene(ambient=NO_AMBIENT), c, SHADOWS


@_figure("fig14", "shadows plus the ambient constant N = 0.5 (report 4.3)")
def _fig14(c):
    return cornell_scene(), c, SHADOWS


@_figure("fig15", "fig14 with two diffuse spheres (report 5)")
def _fig15(c):
    return cornell_scene(spheres=True), c, SHADOWS


MIRROR = make_material("mirror", (1.0, 1.0, 1.0))
GLASS = make_material("glass", (1.0, 1.0, 1.0), ior=1.52)
SMOKED_GLASS = make_material("glass", (1.0, 1.0, 1.0), ior=1.52, absorption=0.05)
FRESNEL_GLASS = make_material("glass_fresnel", (1.0, 1.0, 1.0), ior=1.52)
SPECULAR = Settings(shading="direct", shadows=True, max_bounces=10)
#: Rays entering the glass block through its top reflect totally off its
#: sides about 14 times before they reach the floor: 10 bounces would show
#: the void there.
GLASS_BOUNCES = SPECULAR.replace(max_bounces=20)

#: Fig. 29's changed colours (the report changes the void and the diffuse
#: colours without giving them): softer walls and a pale blue void.
FIG29_COLOURS = {
    "red": (0.63, 0.16, 0.13),
    "yellow": (0.70, 0.62, 0.22),
    "green": (0.22, 0.55, 0.25),
    "cyan": (0.30, 0.60, 0.65),
    "blue": (0.20, 0.25, 0.60),
    "purple": (0.50, 0.25, 0.60),
    "white": (0.70, 0.70, 0.68),
}
FIG29_VOID = (0.55, 0.65, 0.80)


@_figure("fig16", "mirror sphere in the right wall and a mirror tall block (report 7)")
def _fig16(c):
    scene = cornell_scene(spheres=True, materials={"wall sphere": MIRROR, "tall block": MIRROR})
    return scene, c, SPECULAR


@_figure("fig17", "refraction only through a glass short block, mirror tall block (report 8)")
def _fig17(c):
    scene = cornell_scene(spheres=True, materials={"short block": GLASS, "tall block": MIRROR, "wall sphere": MIRROR})
    return scene, c, GLASS_BOUNCES


@_figure("fig17_smoked", "fig17 with 5% of the refracted light lost on entering the glass (report 8)")
def _fig17_smoked(c):
    scene = cornell_scene(
        spheres=True, materials={"short block": SMOKED_GLASS, "tall block": MIRROR, "wall sphere": MIRROR}
    )
    return scene, c, GLASS_BOUNCES


#: The zoomed-in mirror view of figs. 22-25 ("a zoom on the mirror after a few
#: forward camera translations and a rotation"): forward 1.2, then turned left
#: 0.25 rad, so the mirror tall block, with the glass block and the floor
#: sphere reflected in it, fills the middle of the frame.
MIRROR_FORWARD = 1.2
MIRROR_TURN = -0.25


def _fig17_with(view, aa):
    """A figure builder: fig. 17's scene and settings (20 bounces) with ``aa``, through ``view(camera)``."""

    def build(c):
        scene, camera, settings = _fig17(c)
        return scene, view(camera), settings.replace(aa=aa)

    return build


def _mirror_view(c):
    return cam.rotate_yaw(cam.move(c, forward=MIRROR_FORWARD), MIRROR_TURN)


for _name, _aa, _what in (
    ("fig22", "none", "anti-aliasing off"),
    ("fig23", "uniform", "uniform 8x anti-aliasing of edge pixels"),
    ("fig24", "jittered:8", "jittered 8x (2 x 4 grid) anti-aliasing of edge pixels"),
    ("fig25", "jittered:16", "jittered 16x (4 x 4 grid) anti-aliasing of edge pixels"),
):
    _figure(_name, f"fig17 zoomed in on the mirror, {_what} (report 9.4)")(_fig17_with(_mirror_view, _aa))
_figure("fig27", "the whole fig17 scene, anti-aliasing off (report 9.4)")(_fig17_with(lambda c: c, "none"))
_figure("fig28", "the whole fig17 scene, jittered 16x anti-aliasing of edge pixels (report 9.4)")(
    _fig17_with(lambda c: c, "jittered:16")
)


@_figure("fig29", "glass refraction and reflection, semi-specular, 20 bounces, new colours (report 10)")
def _fig29(c):
    semi = make_material("semi_specular", FIG29_COLOURS["blue"], reflectance=0.8)
    scene = cornell_scene(
        spheres=True,
        colours=FIG29_COLOURS,
        void=FIG29_VOID,
        materials={
            "short block": FRESNEL_GLASS,
            "floor sphere": FRESNEL_GLASS,
            "wall sphere": MIRROR,
            "tall block": semi,
        },
    )
    return scene, c, SPECULAR.replace(max_bounces=20)


#: Photon mapping (docs/photon-mapping.md): the physical model's caustics from the point light.
PHOTONS = Settings(integrator="photon", model="physical", photons=1 << 16, photon_passes=16, max_depth=8)


@_figure("fig29_caustics", "fig29's glass and mirror objects under its point light, physical model: "
                           "caustics by stochastic progressive photon mapping, 16 passes of 65536 photons, black void")
def _fig29_caustics(c):
    scene, camera, _ = _fig29(c)
    # No environment: the physical model would light the room through its openings with the pale
    # void as a sky (4 pi^2 R^2 L of photons, most of them spent outside the box); the caustics
    # are the point light's.
    return scene.replace(void=jnp.zeros(3, jnp.float32)), camera, PHOTONS


@_figure("fig17_caustics", "fig17's glass block and mirrors under its point light, physical model: the glass "
                           "block's caustic by stochastic progressive photon mapping, 16 passes of 65536 photons")
def _fig17_caustics(c):
    scene, camera, _ = _fig17(c)
    return scene, camera, PHOTONS  # fig17's void is already black


def small_area_light(scene: Scene, side: float = 0.1) -> Scene:
    """``scene`` with its point light replaced by a small area light of the same power: a
    one-sided Lambertian square of side ``side`` (world units; the box is 2 wide) centred on
    the point light and facing down (``+y``), of radiance ``L = P / (pi side^2)``.

    For comparisons a path tracer can take part in: a point light's caustic through glass is a
    path it never finds, a small area light's it finds by BSDF samples that happen to hit the
    square (docs/photon-mapping.md)."""
    from ..meshes import Mesh
    from ..scene import add_meshes

    if not (np.isfinite(side) and side > 0):
        raise SceneError(f"side: expected a length > 0 in world units, got {side}")
    p = np.asarray(scene.light.position, np.float64)
    power = np.asarray(scene.light.power, np.float64)
    h = side / 2
    v = p + np.array([[-h, 0.0, -h], [-h, 0.0, h], [h, 0.0, h], [h, 0.0, -h]])
    mesh = Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), name="small light")  # (v1 - v0) x (v2 - v0) along +y
    radiance = tuple(float(x) for x in power / (np.pi * side * side))
    return add_meshes(scene, [(mesh, make_material("emitter", (1.0, 1.0, 1.0), radiance=radiance))])


def _soft(jittered: bool, n: int):
    def build(c):
        return cornell_scene(area_light=(n, n, jittered)), c, SHADOWS

    return build


for _fig, _n in (("fig31", 4), ("fig32", 8), ("fig33", 16)):
    _figure(_fig, f"soft shadows: {_n * _n} uniform lights on the ceiling opening (report 11.1)")(_soft(False, _n))
for _fig, _n in (("fig35", 4), ("fig36", 8), ("fig37", 16)):
    _figure(_fig, f"soft shadows: {_n * _n} jittered lights on the ceiling opening (report 11.2)")(_soft(True, _n))

#: §12's final room: semi-specular walls (r = 0.8), fig. 29's glass and mirror
#: objects and colours, a light fixture under the opening.
SEMI_SPECULAR_WALLS = make_material("semi_specular", reflectance=0.8)


def final_scene(nx: int, ny: int, jittered: bool) -> Scene:
    """The room of §12 / fig. 39 lit by an ``nx x ny`` grid."""
    semi = make_material("semi_specular", FIG29_COLOURS["blue"], reflectance=0.8)
    return cornell_scene(
        spheres=True,
        colours=FIG29_COLOURS,
        void=FIG29_VOID,
        area_light=(nx, ny, jittered),
        closed=True,
        materials={
            "walls": SEMI_SPECULAR_WALLS,
            "short block": FRESNEL_GLASS,
            "floor sphere": FRESNEL_GLASS,
            "wall sphere": MIRROR,
            "tall block": semi,
        },
    )


FINAL = Settings(shading="direct", shadows=True, max_bounces=20, min_weight=1e-4)


@_figure("fig38", "the multithreading benchmark scene: final room, 1 light, 15 bounces (report 12.1)", (250, 250))
def _fig38(c):
    return final_scene(1, 1, False), c, FINAL.replace(max_bounces=15)


@_figure("fig39", "the final scene: closed room, 256 jittered lights, 20 bounces, jittered 16x AA on edges (report 12)",
         (2000, 2000))
def _fig39(c):
    return final_scene(16, 16, True), c, FINAL.replace(aa="jittered:16")


@_figure("final_caustics", "fig39's closed room lit by its ceiling opening as a Lambertian area light, physical "
                           "model: the caustics under the glass sphere and block by photon mapping, "
                           "16 passes of 65536 photons")
def _final_caustics(c):
    # The opening's emitter is the light (the report's grid of point lights is its model's
    # stand-in for it); the room is closed, so a void sky would only spend photons outside it.
    scene = final_scene(1, 1, False).replace(void=jnp.zeros(3, jnp.float32))
    return scene, c, PHOTONS


#: The pool's water level (``+y`` points down: the floor is at 1, the ceiling at -1).
WATER_LEVEL = 0.45
#: Water: the report's glass kind with water's index of refraction.
WATER = make_material("glass", (1.0, 1.0, 1.0), ior=1.33)


def pool_waves(time: float = 0.0):
    """The pool's waves (:func:`jaxrt.textures.gerstner_waves`): three wind waves and a long swell, in
    world units (the box is 2 wide), at ``time`` seconds."""
    from ..textures import gerstner_waves

    return gerstner_waves(
        directions=[(1.0, 0.35), (-0.4, 1.0), (0.8, -0.9), (0.2, 1.0)],
        wavelengths=[0.41, 0.23, 0.13, 1.3],
        amplitudes=[0.008, 0.004, 0.0016, 0.03],
        steepness=[0.6, 0.5, 0.4, 0.2],
        phases=[0.0, 1.3, 2.1, 0.7],
        time=time,
    )


def water_scene(time: float = 0.0) -> Scene:
    """The course box as a pool: a flat water surface (IOR 1.33) across the box at :data:`WATER_LEVEL`,
    its shading normal perturbed by :func:`pool_waves` at ``time`` (a normal map; the geometry stays flat)."""
    from ..meshes import Mesh
    from ..textures import NORMAL, with_textures

    y = WATER_LEVEL
    corners = np.array([(-1.0, y, -1.0), (1.0, y, -1.0), (1.0, y, 1.0), (-1.0, y, 1.0)])
    # wound so the outward normal (the air side, toward the camera and the light) is -y
    surface = Mesh(vertices=corners, faces=np.array([(0, 2, 1), (0, 3, 2)]), name="water surface")
    scene = cornell_scene(meshes=[(surface, WATER)])
    return with_textures(scene, {(scene.materials.count - 1, NORMAL): pool_waves(time)})


def at_time(scene: Scene, time) -> Scene:
    """``scene`` with every wave normal map at ``time`` (s; traced, so frames over time share one program)."""
    from ..textures import GerstnerWaves, Textures

    tex = scene.textures
    if tex is None or not any(isinstance(m, GerstnerWaves) for m in tex.maps):
        raise SceneError("time: the scene has no waves to move; use a scene with water (e.g. 'water')")
    maps = tuple(m.__class__(**{**m.__dict__, "time": jnp.asarray(time, jnp.float32)})
                 if isinstance(m, GerstnerWaves) else m for m in tex.maps)
    return scene.replace(textures=Textures(maps, tex.bindings))


@_figure("water", "beyond the report: the course box as a pool, water (IOR 1.33) with Gerstner waves as a normal map")
def _water(c):
    return water_scene(), c, SPECULAR


PRESETS: dict[str, str] = {name: desc for name, (desc, _, _) in _FIGURES.items()}
"""Preset name -> one-line description, in the report's order (``jaxrt scenes`` lists them;
:func:`get_preset` builds one)."""


def default_size(name: str) -> tuple[int, int]:
    """The preset's own image size (the report's), e.g. 2000 x 2000 for fig39."""
    _check_name(name)
    return _FIGURES[name][2]


def _check_name(name: str) -> None:
    if name not in _FIGURES:
        raise SceneError(f"scene: unknown scene {name!r}; run 'jaxrt scenes' to list them ({', '.join(_FIGURES)})")


def get_preset(name: str, width: int | None = None, height: int | None = None) -> Preset:
    """Build preset ``name`` (at its own size unless ``width``/``height`` are given).

    Raises :class:`SceneError` for unknown names.
    """
    _check_name(name)
    description, build, (w0, h0) = _FIGURES[name]
    width = w0 if width is None else width
    height = h0 if height is None else height
    scene, camera, settings = build(cam.make_camera(width, height))
    return Preset(name, description, scene, camera, settings)
