"""Pinhole camera (report §2-§3).

The camera is a pytree: position, rotation and focal length are traced (a
fly-through never recompiles); the image size is static. All moves are pure
functions returning a new camera.

Conventions (the course lab's, see ``docs/conventions.md``): world +y points
down, the camera looks along its local +z, and the primary ray of pixel column
``x``, row ``y`` has local direction ``(x + 0.5 - W/2, y + 0.5 - H/2, f)``.
The world direction is ``R @ local``, so the columns of ``R`` are the camera's
right, down and forward axes; that is what the report's eq. 3 reads off ``R``
(its indices are GLM's column-major ``R[column][row]``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._types import Array
from .scene import SceneError, pytree_dataclass, real_numbers
from .vec import V3, dot

#: Largest image side accepted; 2**15 keeps pixel ids inside int32 with room.
MAX_IMAGE_SIDE = 32768


@pytree_dataclass(static=("width", "height"))
class Camera:
    """A pinhole camera.

    Attributes:
      position: ``(3,)`` world-space centre of projection.
      rotation: ``(3, 3)`` camera-to-world rotation ``R`` (eq. 2).
      focal: scalar focal length in pixels (the lab uses ``f = width``).
      width: static image width in pixels.
      height: static image height in pixels.
    """

    position: Array
    rotation: Array
    focal: Array
    width: int = 500
    height: int = 500

    @property
    def right(self) -> Array:
        """``(3,)`` the camera's right axis in world space (column 0 of ``R``)."""
        return self.rotation[:, 0]

    @property
    def down(self) -> Array:
        """``(3,)`` the camera's down axis in world space (column 1 of ``R``; +y is down)."""
        return self.rotation[:, 1]

    @property
    def forward(self) -> Array:
        """``(3,)`` the viewing direction in world space (column 2 of ``R``)."""
        return self.rotation[:, 2]

    @property
    def fov_degrees(self) -> Array:
        """Horizontal field of view, ``2 atan(W / 2f)`` (about 53.13 degrees when f = W)."""
        return jnp.degrees(2 * jnp.arctan(self.width / 2 / self.focal))


def check_size(width, height) -> tuple[int, int]:
    """Validate an image size; raises :class:`SceneError` naming the bad field."""
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise SceneError(f"{name}: {v!r} is not a whole number of pixels; use e.g. {name}=500")
        if not 1 <= v <= MAX_IMAGE_SIDE:
            raise SceneError(f"{name}: {v} pixels is out of range; use 1..{MAX_IMAGE_SIDE}")
    return int(width), int(height)


@jax.jit
def _cos_sin(theta):
    return jnp.cos(theta), jnp.sin(theta)


def yaw_matrix(theta) -> Array:
    """The report's eq. 2: rotation by ``theta`` radians about the y axis.

    A concrete scalar angle takes one small compiled program (cos and sin) and
    assembles the matrix on the host; done op by op on the device it was five
    programs, each compiled or loaded from the cache at every start.
    """
    if _traced(theta) or np.ndim(theta) != 0:
        c, s = jnp.cos(theta), jnp.sin(theta)
        z, o = jnp.zeros_like(c), jnp.ones_like(c)
        return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])
    c, s = (np.asarray(v) for v in _cos_sin(np.float32(theta)))
    z, o = np.float32(0), np.float32(1)
    return jax.device_put(np.array([[c, z, s], [z, o, z], [-s, z, c]], np.float32))


def _traced(*values) -> bool:
    """Whether any of ``values`` (or their leaves) is a tracer: inside ``jit``/``grad``
    the numbers are unknown, so validation is left to the concrete call."""
    return any(isinstance(leaf, jax.core.Tracer) for v in values for leaf in jax.tree.leaves(v))


def _real(name: str, value, fix: str) -> float:
    """One finite real number (not text, not a boolean), or a :class:`SceneError` naming ``name``."""
    if isinstance(value, (str, bytes, bool, np.bool_)) or np.ndim(value) != 0:
        raise SceneError(f"{name}: expected a number, got {value!r}; {fix}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SceneError(f"{name}: expected a number, got {value!r}; {fix}") from None
    if not np.isfinite(v):
        raise SceneError(f"{name}: {v} is not a finite number; {fix}")
    return v


def _point(name: str, value) -> np.ndarray:
    try:
        arr = real_numbers(name, value, "")
    except SceneError:
        arr = None
    if arr is None or arr.shape != (3,):
        raise SceneError(f"{name}: {value!r} is not three finite numbers")
    with np.errstate(over="ignore"):
        arr32 = arr.astype(np.float32)
    if not np.isfinite(arr32).all():
        raise SceneError(f"{name}: {value!r} is not three finite numbers (in float32)")
    return arr32


def make_camera(
    width: int = 500,
    height: int = 500,
    *,
    position=(0.0, 0.0, -3.0),
    yaw: float = 0.0,
    focal: float | None = None,
) -> Camera:
    """The lab's camera: at ``(0, 0, -3)`` looking along +z, ``f = width``.

    Raises :class:`SceneError` naming the argument for a bad size, a focal
    length that is not a positive number, a position that is not three finite
    numbers, or a yaw that is not a finite number of radians (text and
    booleans are not numbers).
    """
    width, height = check_size(width, height)
    fix = "omit it for f = width"
    f = float(width) if focal is None else _real("focal", focal, fix)
    if f <= 0 or not np.isfinite(np.float32(f)):
        raise SceneError(f"focal: {focal!r} is not a positive focal length in pixels; {fix}")
    pos = _point("position", position)
    if not _traced(yaw):
        _real("yaw", yaw, "give the turn about the down axis in radians, e.g. yaw=0.3")
    return Camera(  # device_put of host values: no compiled program (jnp.asarray compiles one per shape)
        position=jax.device_put(pos),
        rotation=yaw_matrix(jnp.float32(yaw) if _traced(yaw) else np.float32(yaw)),
        focal=jax.device_put(np.float32(f)),
        width=width,
        height=height,
    )


def rotate_yaw(camera: Camera, angle) -> Camera:
    """Turn the camera by ``angle`` radians about its down axis (positive turns right).

    A concrete ``angle`` must be a finite number (:class:`SceneError` otherwise);
    a traced one (inside ``jit``) is not checked.
    """
    if not _traced(angle):
        _real("angle", angle, "give the turn in radians, e.g. rotate_yaw(camera, 0.3)")
    return dataclasses.replace(camera, rotation=camera.rotation @ yaw_matrix(jnp.float32(angle)))


def move(camera: Camera, right=0.0, down=0.0, forward=0.0) -> Camera:
    """Translate along the camera's own axes (eq. 3), in world units."""
    step = camera.rotation @ jnp.asarray([right, down, forward], jnp.float32)
    return dataclasses.replace(camera, position=camera.position + step)


#: ``look_at`` refuses an aim this close to ``up`` (sine of the angle): the
#: roll comes from ``cross(up, forward)``, whose float32 direction is noise
#: below about 1e-6; at 1e-5 the camera's right axis is still within 1 %.
LOOK_AT_MIN_SINE = 1e-5


def _unit(a: Array) -> Array:
    return a / jnp.linalg.norm(a)


def look_at(camera: Camera, target, up=(0.0, -1.0, 0.0)) -> Camera:
    """Point the camera at ``target``; ``up`` is -y by the lab's y-down convention.

    With concrete inputs, raises :class:`SceneError` naming ``target`` when it
    is not three finite numbers or sits on the camera (no direction), and
    ``up`` when it is zero or the aim is along it (the roll is undefined).
    Traced inputs (inside ``jit`` or ``grad``) are not checked.
    """
    if not _traced(camera.position, target, up):
        _check_aim(np.asarray(camera.position, np.float32), target, up)
    fwd = _unit(jnp.asarray(target, jnp.float32) - camera.position)
    # (right, down, forward) is right-handed (right x down = forward, as for
    # the identity), so right = down x forward with down = -up.
    right = _unit(jnp.cross(-jnp.asarray(up, jnp.float32), fwd))
    down = jnp.cross(fwd, right)
    return dataclasses.replace(camera, rotation=jnp.stack([right, down, fwd], axis=1))


def _check_aim(position: np.ndarray, target, up) -> None:
    t = _point("target", target)
    u = _point("up", up).astype(np.float64)
    to = (t - position).astype(np.float64)  # the float32 difference look_at computes
    scale = max(float(np.abs(position).max()), float(np.abs(t).max()), 1e-30)
    if np.linalg.norm(to) <= 4 * np.finfo(np.float32).eps * scale:
        raise SceneError(
            f"target: {t.tolist()} is the camera position {position.tolist()}, so there is no direction "
            "to look in; give a target away from the camera"
        )
    if not np.linalg.norm(u) > 0:
        raise SceneError(
            "up: (0, 0, 0) has no direction; give the world's up, e.g. up=(0, -1, 0) (y points down)"
        )
    sine = np.linalg.norm(np.cross(u, to)) / (np.linalg.norm(u) * np.linalg.norm(to))
    if sine < LOOK_AT_MIN_SINE:
        raise SceneError(
            f"up: the target {t.tolist()} is straight along up {u.tolist()} from the camera, so the roll is "
            "undefined; give another up vector or move the target off that line"
        )


def pixel_centres(pixel: Array, width: int) -> tuple[Array, Array]:
    """Flat row-major pixel ids ``(N,)`` -> pixel-centre coordinates ``px, py (N,)``.

    ``pixel % width`` and ``pixel // width`` compile to scalar integer
    divisions on XLA:CPU (about 4x slower here than the rest of ray generation
    together). A float multiply by ``1 / width`` gets the row to within one
    (float32 error is far below one row for images up to 32768 wide), and one
    exact integer correction step makes it exact.
    """
    row = jnp.floor((pixel.astype(jnp.float32) + 0.5) * (1.0 / width)).astype(jnp.int32)
    col = pixel - row * width
    row = jnp.where(col < 0, row - 1, jnp.where(col >= width, row + 1, row))
    col = pixel - row * width
    return col.astype(jnp.float32) + 0.5, row.astype(jnp.float32) + 0.5



def camera_rays(camera: Camera, px, py) -> tuple[V3, V3]:
    """World-space rays through image positions ``(px, py)`` (continuous pixels), as components.

    ``px = x + 0.5`` is the centre of column ``x``; anti-aliasing passes other
    offsets. The local direction ``(px - W/2, py - H/2, f)`` is rotated by
    ``R`` (nine scalar multiply-adds) and normalised with one ``rsqrt``: one
    elementwise pass over the pixels. Returns the origin (three scalars,
    shared by every camera ray) and the unit directions (three arrays of
    ``px``'s shape).
    """
    R, f = camera.rotation, camera.focal
    lx = px - camera.width / 2
    ly = py - camera.height / 2
    # world = R @ (lx, ly, f)
    d = V3(R[0, 0] * lx + R[0, 1] * ly + R[0, 2] * f,
           R[1, 0] * lx + R[1, 1] * ly + R[1, 2] * f,
           R[2, 0] * lx + R[2, 1] * ly + R[2, 2] * f)
    return V3.of(camera.position), d * jax.lax.rsqrt(dot(d, d))


def primary_rays(camera: Camera, px: Array, py: Array) -> tuple[Array, Array]:
    """:func:`camera_rays` as arrays: ``origin (3,)`` (shared) and unit ``direction (..., 3)``."""
    _, d = camera_rays(camera, jnp.asarray(px, jnp.float32), jnp.asarray(py, jnp.float32))
    return camera.position, d.stack()


def move_light(scene, camera: Camera, right=0.0, down=0.0, forward=0.0):
    """Move the scene's point light along the camera's axes (the report's WASDQE keys)."""
    step = camera.rotation @ jnp.asarray([right, down, forward], jnp.float32)
    light = dataclasses.replace(scene.light, position=scene.light.position + step)
    return dataclasses.replace(scene, light=light)
