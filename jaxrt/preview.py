"""Pyvista previews of a scene: its geometry, the point light and the camera.

A preview is a rasterised picture of the *setup*, not of the raytraced image:
the triangles coloured by their material, the spheres, the light as a small
glowing ball and the pinhole camera as a pyramid whose base is its image
plane (optionally showing the rendered frame on it). It answers "where is the
camera, where does it look, where is the light?" while the sliders of the
course notebooks move them.

Two views:

* ``"overview"``: from outside the box, in front, above and to the right, with
  walls seen from behind culled away (a dollhouse view), world ``-y`` up;
* ``"camera"``: through the jaxrt camera itself (same centre, axes and field
  of view), flat colours, no glyphs: a rasteriser's version of the report's
  fig. 2, which must agree with ``render`` pixel for pixel away from edges.

pyvista is an optional dependency (``pip install -e ".[preview]"``) and is
imported inside the functions. Rendering is off-screen through Mesa: EGL
(``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow``, set on import of this
module when unset) with OSMesa as a fallback. With no GL library at all VTK
crashes the process instead of raising, so :func:`gl_available` first tries
off-screen rendering in a subprocess and :func:`preview` raises a
``RuntimeError`` naming the Debian packages to install when it fails.

For notebooks, :func:`explore` is the whole "render + preview + sliders"
template: one compiled kernel, one reused plotter, ipywidgets sliders for the
camera (yaw, right/down/forward) and the light: the point light, or in a
scene with an area light (§11) the light grid with its light surface and the
ceiling's opening (:func:`jaxrt.lights.move_area_light`).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import subprocess
import sys
import textwrap
from typing import Callable, Sequence

import jax.numpy as jnp
import numpy as np

from .camera import Camera, move, move_light, rotate_yaw
from .io import encode_srgb
from .lights import move_area_light
from .render import render
from .settings import Settings
from .scene import Scene

#: VTK reads this when it creates a render window; EGL needs no X display.
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

#: Off-screen window classes tried in order, with the Debian packages they need.
GL_WINDOWS = {
    "vtkEGLRenderWindow": "libegl1 libgl1-mesa-dri",
    "vtkOSOpenGLRenderWindow": "libosmesa6",
}

#: World direction "up" on screen: the scene's +y points down (the floor is at y = +1).
VIEW_UP = (0.0, -1.0, 0.0)

#: Overview eye direction from the scene centre: right (+x), above (-y), in front (-z).
OVERVIEW_DIRECTION = (0.9, -0.75, -2.0)

#: Colour of the light glyph and of the camera pyramid (sRGB 0..1).
LIGHT_COLOUR = (1.0, 0.9, 0.3)
CAMERA_COLOUR = (0.1, 0.1, 0.1)

_PROBE = r"""
import sys
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL classes)
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkRenderingCore import (
    vtkActor, vtkPolyDataMapper, vtkRenderer, vtkRenderWindow, vtkWindowToImageFilter,
)
from vtkmodules.util.numpy_support import vtk_to_numpy

source = vtkSphereSource()
mapper = vtkPolyDataMapper()
mapper.SetInputConnection(source.GetOutputPort())
actor = vtkActor()
actor.SetMapper(mapper)
actor.GetProperty().SetColor(1.0, 0.0, 0.0)
actor.GetProperty().LightingOff()
renderer = vtkRenderer()
renderer.AddActor(actor)
window = vtkRenderWindow()
window.SetOffScreenRendering(1)
window.SetSize(16, 16)
window.AddRenderer(renderer)
window.Render()
grab = vtkWindowToImageFilter()
grab.SetInput(window)
grab.Update()
pixels = vtk_to_numpy(grab.GetOutput().GetPointData().GetScalars())
assert pixels.shape[0] == 256 and pixels[:, 0].max() == 255, "off-screen render came back blank"
print("ok", window.GetClassName())
"""


def _run_probe(window: str, timeout: float = 120.0) -> str | None:
    """Render one sphere off-screen in a fresh Python with window class ``window``.

    Returns the class VTK actually created, or ``None`` when the child failed,
    crashed (VTK segfaults without a GL library) or hung.
    """
    env = dict(os.environ, VTK_DEFAULT_OPENGL_WINDOW=window)
    try:
        out = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=timeout
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    words = out.stdout.split()
    if out.returncode != 0 or len(words) < 2 or words[-2] != "ok":
        return None
    return words[-1]


@functools.cache
def gl_backend() -> str | None:
    """The VTK window class that renders off-screen here (probed once, in subprocesses), or ``None``.

    The class named by ``VTK_DEFAULT_OPENGL_WINDOW`` is tried first, then EGL,
    then OSMesa.
    """
    first = os.environ.get("VTK_DEFAULT_OPENGL_WINDOW", "")
    for window in dict.fromkeys([w for w in (first, *GL_WINDOWS) if w]):
        created = _run_probe(window)
        if created is not None:
            return created
    return None


def gl_available() -> bool:
    """Whether VTK can render off-screen in this environment (probed once, in a subprocess)."""
    return gl_backend() is not None


def _require_gl() -> None:
    backend = gl_backend()
    if backend is None:
        raise RuntimeError(
            "jaxrt.preview: VTK cannot render off-screen here (no working EGL or OSMesa). "
            f"Install the Debian packages {GL_WINDOWS['vtkEGLRenderWindow']} (EGL through Mesa), "
            f"or {GL_WINDOWS['vtkOSOpenGLRenderWindow']} as a fallback, e.g. "
            "'apt-get install libegl1 libgl1-mesa-dri', then restart Python."
        )
    # VTK reads the variable when it creates a window, so this holds even after import.
    os.environ["VTK_DEFAULT_OPENGL_WINDOW"] = backend


def _pv():
    try:
        import pyvista
    except ImportError:
        raise ImportError(
            "jaxrt.preview needs pyvista; install the extra: pip install -e '.[preview]'"
        ) from None
    return pyvista


# --------------------------------------------------------------------------
# Meshes
# --------------------------------------------------------------------------


def _material_rgb(scene: Scene, material) -> tuple[np.ndarray, np.ndarray]:
    albedo = np.asarray(scene.materials.albedo, np.float32)[np.asarray(material)]
    return albedo, encode_srgb(albedo)


def triangle_mesh(scene: Scene):
    """The scene's triangles as one ``pyvista.PolyData``, one cell per triangle, in scene order.

    Cell data: ``albedo (T, 3)`` linear, ``rgb (T, 3)`` uint8 sRGB of the
    albedo (the colours the flat render of fig. 2 shows) and ``material (T,)``.
    Cells are wound ``v0, v2, v1`` so that VTK's normal is the scene's geometric
    normal ``normalize(cross(v2 - v0, v1 - v0))``.
    """
    pv = _pv()
    v = np.asarray(scene.triangles.vertices, np.float64)
    n = len(v)
    k = 3 * np.arange(n)
    faces = np.column_stack([np.full(n, 3), k, k + 2, k + 1]).ravel()
    mesh = pv.PolyData(v.reshape(-1, 3), faces)
    material = np.asarray(scene.triangles.material)
    mesh.cell_data["albedo"], mesh.cell_data["rgb"] = _material_rgb(scene, material)
    mesh.cell_data["material"] = material
    return mesh


def sphere_mesh(scene: Scene, resolution: int = 48):
    """The scene's spheres merged into one ``PolyData`` with ``albedo``, ``rgb``, ``sphere`` cell data."""
    pv = _pv()
    parts = []
    centers = np.asarray(scene.spheres.center, np.float64)
    radii = np.asarray(scene.spheres.radius, np.float64)
    albedo, rgb = _material_rgb(scene, scene.spheres.material)
    for j, (c, r) in enumerate(zip(centers, radii)):
        s = pv.Sphere(radius=float(r), center=c, theta_resolution=resolution, phi_resolution=resolution)
        s.cell_data["albedo"] = np.tile(albedo[j], (s.n_cells, 1))
        s.cell_data["rgb"] = np.tile(rgb[j], (s.n_cells, 1))
        s.cell_data["sphere"] = np.full(s.n_cells, j)
        parts.append(s)
    if not parts:
        return pv.PolyData()
    return parts[0].merge(parts[1:]) if len(parts) > 1 else parts[0]


def light_mesh(scene: Scene, radius: float | None = None):
    """The point light as a small sphere at ``scene.light.position`` (radius 3 % of the scene's size)."""
    pv = _pv()
    r = 0.03 * scene.scale if radius is None else radius
    return pv.Sphere(radius=r, center=np.asarray(scene.light.position, np.float64))


def image_plane_corners(camera: Camera, depth: float) -> np.ndarray:
    """World positions ``(4, 3)`` of the image plane's corners at ``depth`` along the camera's axis.

    Order: top-left, top-right, bottom-right, bottom-left as seen by the
    camera (row 0 of the image is the top; the camera's ``down`` axis points
    to the bottom). The corner of pixel edge ``(x, y)`` has local direction
    ``(x - W/2, y - H/2, f)``, scaled here so its forward component is ``depth``.
    """
    w, h, f = camera.width / 2.0, camera.height / 2.0, float(camera.focal)
    local = np.array([[-w, -h, f], [w, -h, f], [w, h, f], [-w, h, f]]) * (depth / f)
    R = np.asarray(camera.rotation, np.float64)
    return np.asarray(camera.position, np.float64) + local @ R.T


def camera_meshes(camera: Camera, depth: float = 0.8) -> dict:
    """The pinhole camera as pyvista meshes, from its position, rotation, focal length and size.

    Returns ``{"frustum", "image_plane", "up"}``: the pyramid's edges (lines
    from the centre of projection to the image plane's corners, and its
    border), the image plane as a textured quad (texture coordinates put
    image row 0 at the top) and a small triangle on the top edge marking the
    camera's up side.
    """
    pv = _pv()
    apex = np.asarray(camera.position, np.float64)
    corners = image_plane_corners(camera, depth)
    points = np.vstack([apex, corners])
    lines = [2, 0, 1, 2, 0, 2, 2, 0, 3, 2, 0, 4, 5, 1, 2, 3, 4, 1]
    frustum = pv.PolyData(points, lines=np.asarray(lines))
    plane = pv.PolyData(corners, faces=np.asarray([4, 0, 1, 2, 3]))
    plane.active_texture_coordinates = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    top_mid = (corners[0] + corners[1]) / 2
    half_w = (corners[1] - corners[0]) / 2
    up_dir = corners[0] - corners[3]  # bottom-left -> top-left
    tip = top_mid + 0.25 * up_dir
    marker = np.vstack([top_mid - 0.3 * half_w, top_mid + 0.3 * half_w, tip])
    up = pv.PolyData(marker, faces=np.asarray([3, 0, 1, 2]))
    return {"frustum": frustum, "image_plane": plane, "up": up}


def segment_mesh(start, end):
    """Line segments ``start[i] -> end[i]`` (both ``(N, 3)``) as one ``PolyData``, e.g. rays to their hits."""
    pv = _pv()
    start = np.atleast_2d(np.asarray(start, np.float64))
    end = np.atleast_2d(np.asarray(end, np.float64))
    n = len(start)
    points = np.empty((2 * n, 3))
    points[0::2], points[1::2] = start, end
    lines = np.column_stack([np.full(n, 2), 2 * np.arange(n), 2 * np.arange(n) + 1]).ravel()
    return pv.PolyData(points, lines=lines)


# --------------------------------------------------------------------------
# Plotters and screenshots
# --------------------------------------------------------------------------


def _cameras(camera) -> list[Camera]:
    return [camera] if isinstance(camera, Camera) else list(camera)


def overview_view(scene: Scene, cameras: Sequence[Camera], direction=OVERVIEW_DIRECTION):
    """A pyvista ``camera_position`` ``(eye, focal point, up)`` that frames the geometry and cameras."""
    pts = [np.asarray(scene.triangles.vertices, np.float64).reshape(-1, 3)]
    pts += [np.asarray(c.position, np.float64)[None] for c in cameras]
    if scene.has_spheres:
        pts.append(np.asarray(scene.spheres.center, np.float64))
    pts = np.concatenate(pts)
    lo, hi = pts.min(0), pts.max(0)
    centre = (lo + hi) / 2
    d = np.asarray(direction, np.float64)
    eye = centre + d / np.linalg.norm(d) * 3.0 * float(np.max(hi - lo))
    return [tuple(eye), tuple(centre), VIEW_UP]


def _add_scene(plotter, scene: Scene, *, view: str) -> None:
    culling = "back" if view == "overview" else None  # see into the box from outside
    lit = view == "overview"  # the camera view shows flat colours, as the flat render does
    if scene.triangles.count:
        plotter.add_mesh(
            triangle_mesh(scene), scalars="rgb", rgb=True, culling=culling, lighting=lit, name="triangles"
        )
    if scene.has_spheres:
        plotter.add_mesh(
            sphere_mesh(scene), scalars="rgb", rgb=True, lighting=lit, smooth_shading=True, name="spheres"
        )


def _add_glyphs(plotter, scene: Scene, cameras: Sequence[Camera], image, depth: float) -> None:
    pv = _pv()
    plotter.add_mesh(light_mesh(scene), color=LIGHT_COLOUR, lighting=False, name="light")
    for i, cam in enumerate(cameras):
        m = camera_meshes(cam, depth)
        plotter.add_mesh(
            m["frustum"], color=CAMERA_COLOUR, line_width=2, lighting=False, name=f"frustum{i}"
        )
        plotter.add_mesh(m["up"], color=CAMERA_COLOUR, lighting=False, name=f"up{i}")
        if image is not None and i == 0:
            tex = pv.Texture(np.ascontiguousarray(_uint8(image)))  # pyvista puts row 0 at t = 1
            plotter.add_mesh(m["image_plane"], texture=tex, lighting=False, name=f"plane{i}")
        else:
            plotter.add_mesh(
                m["image_plane"], color="white", opacity=0.35, lighting=False, name=f"plane{i}"
            )


def _uint8(image) -> np.ndarray:
    image = np.asarray(image)
    return image if image.dtype == np.uint8 else encode_srgb(image)


def _look_through(plotter, camera: Camera) -> None:
    pos = np.asarray(camera.position, np.float64)
    R = np.asarray(camera.rotation, np.float64)
    plotter.camera_position = [tuple(pos), tuple(pos + R[:, 2]), tuple(-R[:, 1])]
    # VTK's view angle is the vertical field of view; the jaxrt image's is 2 atan(H / 2f).
    fov_v = 2 * np.arctan(camera.height / 2 / float(camera.focal))
    plotter.camera.view_angle = float(np.degrees(fov_v))
    plotter.renderer.ResetCameraClippingRange()


def plot_scene(
    scene: Scene,
    camera: Camera | Sequence[Camera],
    *,
    view: str = "overview",
    image=None,
    rays=None,
    off_screen: bool = True,
    window_size: tuple[int, int] | None = None,
    depth: float = 0.8,
    zoom: float = 1.6,
):
    """A ``pyvista.Plotter`` showing ``scene`` with its light and camera(s); call ``show()`` or ``screenshot()``.

    Args:
      scene: the scene to draw.
      camera: one :class:`~jaxrt.Camera` or several (figs. 3-6 side by side);
        the first is the one ``view="camera"`` looks through.
      view: ``"overview"`` or ``"camera"`` (see the module docstring).
      image: optional rendered frame ``(H, W, 3)`` (linear float or uint8 sRGB)
        shown on the first camera's image plane.
      rays: optional ``(start (N, 3), end (N, 3))`` segments to draw, e.g.
        primary rays to their hits or shadow rays to the light.
      window_size: ``(width, height)`` in pixels; default ``(640, 480)``, and
        the camera's own size for ``view="camera"``.
      depth: distance of the drawn image plane from the centre of projection.
      zoom: overview magnification after fitting everything in the window.

    Raises:
      RuntimeError: when off-screen rendering is unavailable (see :func:`gl_available`).
    """
    if view not in ("overview", "camera"):
        raise ValueError(f"view: unknown view {view!r}; use 'overview' or 'camera'")
    if off_screen:
        _require_gl()
    pv = _pv()
    cameras = _cameras(camera)
    if window_size is None:
        window_size = (cameras[0].width, cameras[0].height) if view == "camera" else (640, 480)
    plotter = pv.Plotter(off_screen=off_screen, window_size=list(window_size))
    void = tuple(encode_srgb(np.asarray(scene.void)) / 255)
    plotter.set_background("white" if view == "overview" else void)
    if view == "camera":
        plotter.ren_win.SetMultiSamples(0)  # hard edges, like one ray per pixel
    _add_scene(plotter, scene, view=view)
    if view == "overview":
        _add_glyphs(plotter, scene, cameras, image, depth)
        if rays is not None:
            plotter.add_mesh(
                segment_mesh(*rays), color=(0.85, 0.1, 0.1), line_width=2, lighting=False, name="rays"
            )
        plotter.camera_position = overview_view(scene, cameras)
        plotter.reset_camera()
        plotter.camera.zoom(zoom)
    else:
        _look_through(plotter, cameras[0])
    return plotter


def preview(
    scene: Scene,
    camera: Camera | Sequence[Camera],
    *,
    off_screen: bool = True,
    window_size: tuple[int, int] | None = None,
    view: str = "overview",
    image=None,
    rays=None,
    depth: float = 0.8,
    zoom: float = 1.6,
) -> np.ndarray:
    """Screenshot ``(height, width, 3)`` uint8 of :func:`plot_scene` (the window is closed afterwards).

    With ``off_screen=False`` an interactive window opens first and the image
    is taken when it closes.

    Raises:
      RuntimeError: naming the Debian packages to install when VTK cannot render
        off-screen (``libegl1 libgl1-mesa-dri``, or ``libosmesa6``).
    """
    plotter = plot_scene(
        scene, camera, view=view, image=image, rays=rays, off_screen=off_screen,
        window_size=window_size, depth=depth, zoom=zoom,
    )
    try:
        if off_screen:
            img = plotter.screenshot(return_img=True)
        else:
            img = plotter.show(return_img=True)
    finally:
        plotter.close()
    return np.asarray(img)[..., :3]


# --------------------------------------------------------------------------
# The notebooks' template: render + preview + sliders
# --------------------------------------------------------------------------


def show_images(
    images, titles: Sequence[str] | None = None, *, ncols: int | None = None, size: float = 3.2
):
    """A grid of images (linear float renders are sRGB-encoded, uint8 shown as is); returns a closed Figure.

    Closed so that a notebook shows it once, as the value of the cell.
    """
    import matplotlib.pyplot as plt

    images = list(images)
    ncols = min(len(images), 4) if ncols is None else ncols
    nrows = -(-len(images) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(size * ncols, size * nrows), squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        ax.set_axis_off()
        if k < len(images):
            ax.imshow(_uint8(images[k]))
            if titles is not None:  # wrapped to the panel: about ten characters per inch
                ax.set_title(textwrap.fill(titles[k], width=max(12, int(size * 10))), fontsize=10)
    fig.tight_layout()
    plt.close(fig)
    return fig


#: Slider name -> (min, max, step, description). Camera moves are along the
#: camera's own axes after the yaw turn (eq. 2-3); light moves are along the
#: starting camera's axes (the report's WASDQE keys). An area light's opening
#: stops at the walls (see :func:`jaxrt.lights.move_area_light`).
SLIDERS = {
    "yaw": (-1.0, 1.0, 0.05, "yaw (rad)"),
    "right": (-1.0, 1.0, 0.05, "cam right"),
    "down": (-1.0, 1.0, 0.05, "cam down"),
    "forward": (-1.5, 2.0, 0.05, "cam forward"),
    "focal_scale": (0.5, 2.0, 0.05, "focal ×"),
    "light_right": (-0.9, 0.9, 0.05, "light right"),
    "light_down": (-0.4, 1.4, 0.05, "light down"),
    "light_forward": (-0.3, 1.6, 0.05, "light fwd"),
}

CAMERA_SLIDERS = ("yaw", "right", "down", "forward")
LIGHT_SLIDERS = ("light_right", "light_down", "light_forward")


@dataclasses.dataclass
class Explorer:
    """One scene with one compiled kernel and one reused off-screen plotter.

    ``frame(**moves)`` renders with :func:`jaxrt.render` (moving the camera or
    the light changes only traced arrays, so nothing recompiles), updates the
    preview and returns a matplotlib figure of both side by side.
    ``widget(...)`` wraps ``frame`` in ``ipywidgets.interactive``.

    Later sections add their own controls (a material's reflectance, the
    bounce limit, an anti-aliasing scheme) with ``adjust``: a function
    ``adjust(scene, camera, settings, **extra) -> (scene, camera, settings)``
    that receives the values of the ``extra`` widgets given to ``widget``.
    Changing a static setting compiles one kernel per distinct value.
    """

    scene: Scene
    camera: Camera
    settings: Settings = Settings()
    show_preview: bool = True
    preview_size: tuple[int, int] = (480, 360)
    panel_size: float = 4.2
    title: str = ""
    adjust: Callable[..., tuple[Scene, Camera, Settings]] | None = None

    def __post_init__(self):
        self._plotter = None

    def state(self, yaw=0.0, right=0.0, down=0.0, forward=0.0, focal_scale=1.0,
              light_right=0.0, light_down=0.0, light_forward=0.0,
              **extra) -> tuple[Scene, Camera, Settings]:
        """The moved ``(scene, camera, settings)``: turn by ``yaw``, then move along the turned axes (eq. 2-3).

        ``extra`` goes to ``adjust``; without one, extra values are an error.
        """
        cam = move(rotate_yaw(self.camera, yaw), right=right, down=down, forward=forward)
        if focal_scale != 1.0:
            cam = dataclasses.replace(cam, focal=self.camera.focal * np.float32(focal_scale))
        if self.scene.area_light is None:
            scene = move_light(
                self.scene, self.camera, right=light_right, down=light_down, forward=light_forward
            )
        else:  # §11: the grid, its light surface and the ceiling's opening (lights.move_area_light)
            step = self.camera.rotation @ jnp.asarray([light_right, light_down, light_forward], jnp.float32)
            scene = move_area_light(self.scene, step)
        settings = self.settings
        if self.adjust is not None:
            scene, cam, settings = self.adjust(scene, cam, settings, **extra)
        elif extra:
            raise TypeError(f"unknown controls {sorted(extra)}; pass adjust= to use them")
        return scene, cam, settings

    def render(self, **moves) -> np.ndarray:
        """The raytraced frame ``(H, W, 3)`` linear float32 after ``moves``."""
        return np.asarray(render(*self.state(**moves)))

    def preview(self, scene: Scene, camera: Camera, image=None) -> np.ndarray:
        """Overview screenshot of ``scene`` and ``camera``; the plotter and its view are kept between calls."""
        if self._plotter is None:
            self._plotter = plot_scene(scene, camera, image=image, window_size=self.preview_size)
        else:
            if scene.area_light is not None:  # its light surface and opening move with it
                _add_scene(self._plotter, scene, view="overview")
            _add_glyphs(self._plotter, scene, [camera], image, depth=0.8)
        return np.asarray(self._plotter.screenshot(return_img=True))[..., :3]

    def frame(self, **moves):
        """Render, preview and draw after ``moves`` (see :data:`SLIDERS`); returns a closed matplotlib Figure."""
        scene, cam, settings = self.state(**moves)
        image = encode_srgb(np.asarray(render(scene, cam, settings)))
        images, titles = [image], ["jaxrt.render"]
        if self.show_preview:
            images.append(self.preview(scene, cam, image))
            titles.append("scene preview (pyvista)")
        fig = show_images(images, titles, size=self.panel_size)
        if self.title:
            fig.suptitle(self.title)
        return fig

    def widget(self, sliders: Sequence[str] = CAMERA_SLIDERS + LIGHT_SLIDERS, *,
               extra: dict | None = None, **initial):
        """``ipywidgets.interactive`` with a slider per name in ``sliders``, redrawing ``frame`` on change.

        ``extra`` maps further keyword names to ipywidgets (``IntSlider``,
        ``Dropdown``...) whose values reach ``adjust``; ``initial`` sets
        starting values of the named sliders, or fixes moves without a slider.
        The first frame is drawn here and an error in it is raised
        (``interactive`` itself would only print it), so a notebook run
        headless fails loudly.
        """
        import ipywidgets as w
        from IPython.display import display

        errors = []

        def draw(**moves):
            try:
                display(self.frame(**moves))
            except Exception as e:  # noqa: BLE001  (re-raised below for the first frame)
                errors.append(e)
                raise

        controls = {}
        for name in sliders:
            lo, hi, step, label = SLIDERS[name]
            value = float(initial.get(name, 1.0 if name == "focal_scale" else 0.0))
            controls[name] = w.FloatSlider(
                value=value, min=lo, max=hi, step=step, description=label, continuous_update=False,
                style={"description_width": "initial"},
            )
        fixed = {k: w.fixed(v) for k, v in initial.items() if k not in controls}
        ui = w.interactive(draw, **controls, **(extra or {}), **fixed)
        if errors:
            raise errors[0]
        return ui

    def close(self) -> None:
        """Close the off-screen plotter (frees its GL context)."""
        if self._plotter is not None:
            self._plotter.close()
            self._plotter = None


def explore(scene: Scene, camera: Camera, settings: Settings = Settings(), *,
            sliders: Sequence[str] = CAMERA_SLIDERS + LIGHT_SLIDERS, extra: dict | None = None,
            adjust: Callable | None = None, preview: bool = True, **kwargs):
    """Render + preview + sliders in one call: ``explore(p.scene, p.camera, p.settings)`` in a notebook cell.

    Returns the ``ipywidgets.interactive`` (displayed when it is the cell's
    last expression); ``widget.explorer`` is the :class:`Explorer` behind it.
    A later section's own control, e.g. a reflectance slider::

        def with_reflectance(scene, camera, settings, r):
            refl = scene.materials.reflectance.at[7].set(r)
            m = scene.materials.replace(reflectance=refl)
            return scene.replace(materials=m), camera, settings

        explore(p.scene, p.camera, p.settings, adjust=with_reflectance,
                extra={"r": ipywidgets.FloatSlider(value=0.8, min=0, max=1, step=0.05)})
    """
    ex = Explorer(scene, camera, settings, show_preview=preview, adjust=adjust, **kwargs)
    ui = ex.widget(sliders, extra=extra)
    ui.explorer = ex
    return ui
