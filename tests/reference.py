"""An independent float64 NumPy renderer of the report's §2-§5, for the tests.

Written from ``/work/shared/reference/cornell-box.md`` alone: it builds its own
Cornell box from the vertex table, its own pinhole rays, intersects with
Cramer's rule and the textbook quadratic in float64, and shades with eq. 4-5.
It imports nothing from ``jaxrt``, so a test that compares the two checks
jaxrt's geometry, camera, intersection and shading at once.

Everything is vectorised over rays with NumPy (``(N, 3)`` arrays); a 64x64
frame takes a fraction of a second. Functions take plain numbers, so a test
can feed it the camera, light and sphere values of any jaxrt preset.

Extending it with the recursive materials of §7-§10 (mirror, glass,
semi-specular): :class:`Material` already carries ``kind``, ``ior``,
``reflectance`` and ``absorption``; :func:`closest_hits` returns the full
surface record (point, facing normal, geometric normal, material) for any
batch of rays, including a batch of one; :func:`diffuse_colour` is the
non-recursive leaf. A per-ray recursive variant only has to call
``closest_hits(scene, o[None], d[None])``, dispatch on
``scene.materials[m].kind`` and recurse on the reflected or refracted ray
with an origin from :func:`offset_origin` (see :func:`radiance`, which
refuses non-diffuse materials rather than silently shading them diffuse).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

# --------------------------------------------------------------------------
# The course Cornell box, from the vertex table
# --------------------------------------------------------------------------

#: Side length of the lab's box before it is mapped into ``[-1, 1]^3``.
L = 555.0

#: Linear RGB reflectances by name.
COLOURS = {
    "green": (0.15, 0.75, 0.15),
    "purple": (0.75, 0.15, 0.75),
    "yellow": (0.75, 0.75, 0.15),
    "cyan": (0.15, 0.75, 0.75),
    "white": (0.75, 0.75, 0.75),
    "red": (0.75, 0.15, 0.15),
    "blue": (0.15, 0.15, 0.75),
}

_ROOM = {
    "A": (L, 0, 0), "B": (0, 0, 0), "C": (L, 0, L), "D": (0, 0, L),
    "E": (L, L, 0), "F": (0, L, 0), "G": (L, L, L), "H": (0, L, L),
}
_SHORT_BLOCK = {
    "A": (290, 0, 114), "B": (130, 0, 65), "C": (240, 0, 272), "D": (82, 0, 225),
    "E": (290, 165, 114), "F": (130, 165, 65), "G": (240, 165, 272), "H": (82, 165, 225),
}
_TALL_BLOCK = {
    "A": (423, 0, 247), "B": (265, 0, 296), "C": (472, 0, 406), "D": (314, 0, 456),
    "E": (423, 330, 247), "F": (265, 330, 296), "G": (472, 330, 406), "H": (314, 330, 456),
}
_BLOCK_FACES = ("EBA", "EFB", "FDB", "FHD", "HCD", "HGC", "GEC", "EAC", "GFE", "GHF")

#: ``(surface, colour name, corners, faces)`` in the table's triangle order.
_SURFACES = (
    ("floor", "green", _ROOM, ("CBA", "CDB")),
    ("left wall", "purple", _ROOM, ("AEC", "CEG")),
    ("right wall", "yellow", _ROOM, ("FBD", "HFD")),
    ("ceiling", "cyan", _ROOM, ("EFG", "FHG")),
    ("back wall", "white", _ROOM, ("GDC", "GHD")),
    ("short block", "red", _SHORT_BLOCK, _BLOCK_FACES),
    ("tall block", "blue", _TALL_BLOCK, _BLOCK_FACES),
)

#: Surface names in order, and each surface's colour.
SURFACE_NAMES = tuple(s[0] for s in _SURFACES)
SURFACE_COLOURS = {name: COLOURS[colour] for name, colour, _, _ in _SURFACES}

#: The lab's constants.
CAMERA_POSITION = (0.0, 0.0, -3.0)
LIGHT_POSITION = (0.0, -0.5, -0.7)
LIGHT_POWER = (14.0, 14.0, 14.0)
AMBIENT = (0.5, 0.5, 0.5)
VOID = (0.0, 0.0, 0.0)


def to_unit_cube(p: np.ndarray) -> np.ndarray:
    """Map lab coordinates into ``[-1, 1]^3`` with x and y flipped (+y points down)."""
    q = np.asarray(p, np.float64) * (2.0 / L) - 1.0
    q[..., 0] = -q[..., 0]
    q[..., 1] = -q[..., 1]
    return q


def cornell_box_triangles() -> tuple[np.ndarray, tuple[str, ...]]:
    """The 30 triangles ``(30, 3, 3)`` float64 in the unit cube, and each one's surface name."""
    tris, names = [], []
    for name, _, corners, faces in _SURFACES:
        for face in faces:
            tris.append([corners[k] for k in face])
            names.append(name)
    return to_unit_cube(np.asarray(tris, np.float64)), tuple(names)


# --------------------------------------------------------------------------
# Scene and camera as plain data
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Material:
    """One material. Only ``kind="diffuse"`` is rendered so far; the other fields
    are there for the recursive materials of §7-§10 (``mirror``, ``glass``,
    ``glass_fresnel``, ``semi_specular``)."""

    albedo: tuple[float, float, float]
    kind: str = "diffuse"
    ior: float = 1.52
    reflectance: float = 0.8
    absorption: float = 0.0


@dataclass(frozen=True)
class Scene:
    """Triangles ``(T, 3, 3)``, spheres ``(S, 3)``/``(S,)``, a material table, a point light.

    Primitive ``i < T`` is triangle ``i``; ``T + j`` is sphere ``j``.
    """

    triangles: np.ndarray
    triangle_material: np.ndarray
    sphere_center: np.ndarray
    sphere_radius: np.ndarray
    sphere_material: np.ndarray
    materials: tuple[Material, ...]
    light_position: np.ndarray
    light_power: np.ndarray
    ambient: np.ndarray
    void: np.ndarray

    @property
    def albedo(self) -> np.ndarray:
        """``(M, 3)`` the material table's reflectances."""
        return np.asarray([m.albedo for m in self.materials], np.float64)

    @property
    def primitive_material(self) -> np.ndarray:
        """``(T + S,)`` material row of every primitive, triangles first."""
        return np.concatenate([self.triangle_material, self.sphere_material]).astype(np.int64)


def _vec(x) -> np.ndarray:
    return np.asarray(x, np.float64).reshape(3)


def cornell_box_scene(
    *,
    surface_colours: dict[str, Sequence[float]] | None = None,
    spheres: Sequence[tuple] = (),
    light_position=LIGHT_POSITION,
    light_power=LIGHT_POWER,
    ambient=AMBIENT,
    void=VOID,
) -> Scene:
    """The course box with one material per surface, plus optional spheres.

    Args:
      surface_colours: surface name -> linear RGB; missing names keep the
        table's colour (``{name: (1, 1, 1) for name in SURFACE_NAMES}`` is the
        all-white box of figs. 7-9).
      spheres: ``(center (3,), radius, albedo (3,) or Material)`` per sphere.
      light_position, light_power, ambient, void: as in the lab.
    """
    colours = dict(SURFACE_COLOURS)
    colours.update(surface_colours or {})
    tris, names = cornell_box_triangles()
    materials = [Material(tuple(map(float, colours[n]))) for n in SURFACE_NAMES]
    tri_mat = np.asarray([SURFACE_NAMES.index(n) for n in names], np.int64)
    centers, radii, sph_mat = [], [], []
    for center, radius, look in spheres:
        centers.append(_vec(center))
        radii.append(float(radius))
        sph_mat.append(len(materials))
        materials.append(look if isinstance(look, Material) else Material(tuple(map(float, look))))
    return Scene(
        triangles=tris,
        triangle_material=tri_mat,
        sphere_center=np.asarray(centers, np.float64).reshape(-1, 3),
        sphere_radius=np.asarray(radii, np.float64),
        sphere_material=np.asarray(sph_mat, np.int64),
        materials=tuple(materials),
        light_position=_vec(light_position),
        light_power=_vec(light_power),
        ambient=_vec(ambient),
        void=_vec(void),
    )


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: ``position (3,)``, camera-to-world ``rotation (3, 3)``, ``focal`` in pixels."""

    position: np.ndarray
    rotation: np.ndarray
    focal: float
    width: int
    height: int


def make_camera(width: int, height: int, *, position=CAMERA_POSITION, rotation=None, focal=None) -> Camera:
    """The lab camera by default: at ``(0, 0, -3)``, looking along +z, ``f = width``."""
    rot = np.eye(3) if rotation is None else np.asarray(rotation, np.float64).reshape(3, 3)
    return Camera(_vec(position), rot, float(width if focal is None else focal), int(width), int(height))


def yaw_rotation(theta: float) -> np.ndarray:
    """The report's eq. 2, rotation by ``theta`` about the y axis."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def pixel_rays(camera: Camera, offset=(0.5, 0.5)) -> tuple[np.ndarray, np.ndarray]:
    """Rays through one point of every pixel (the centre by default), row-major, row 0 at the top.

    Returns the shared origin ``(3,)`` and unit directions ``(H * W, 3)``:
    pixel ``(x, y)`` has local direction ``(x + 0.5 - W/2, y + 0.5 - H/2, f)``,
    rotated into the world by ``R``; ``offset`` replaces the two 0.5s.
    """
    y, x = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    ox, oy = offset
    local = np.stack(
        [x + ox - camera.width / 2, y + oy - camera.height / 2, np.full_like(x, camera.focal)], -1
    ).reshape(-1, 3)
    d = local @ camera.rotation.T
    return camera.position.copy(), d / np.linalg.norm(d, axis=-1, keepdims=True)


# --------------------------------------------------------------------------
# Intersection (float64, batched over rays and primitives)
# --------------------------------------------------------------------------


def _triple(a, b, c):
    """Scalar triple product ``a . (b x c)`` = ``det[a, b, c]`` over the last axis."""
    return np.sum(a * np.cross(b, c), axis=-1)


def triangle_distances(o: np.ndarray, d: np.ndarray, tris: np.ndarray, t_min: float = 0.0) -> np.ndarray:
    """``(N, T)`` distance along rays ``o + t d`` to each triangle (``inf`` on a miss).

    Cramer's rule on ``[-d, e1, e2] (t, u, v)^T = o - v0`` (report §1), the
    barycentric tests ``u, v >= 0``, ``u + v <= 1`` and ``t > t_min``. ``o`` is
    ``(3,)`` or ``(N, 3)``.
    """
    o = np.broadcast_to(o, d.shape)[:, None, :]
    d = d[:, None, :]
    v0, e1, e2 = tris[None, :, 0], tris[None, :, 1] - tris[None, :, 0], tris[None, :, 2] - tris[None, :, 0]
    b = o - v0
    det = _triple(-d, e1, e2)
    # Parallel rays (|cos| between ray and plane normal below 1e-12) miss.
    parallel = np.abs(det) <= 1e-12 * np.linalg.norm(np.cross(e1, e2), axis=-1) * np.linalg.norm(d, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(parallel, 1.0, det)
        t = _triple(b, e1, e2) / safe
        u = _triple(-d, b, e2) / safe
        v = _triple(-d, e1, b) / safe
    hit = ~parallel & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > t_min)
    return np.where(hit, t, np.inf)


def sphere_distances(
    o: np.ndarray, d: np.ndarray, center: np.ndarray, radius: np.ndarray, t_min: float = 0.0
) -> np.ndarray:
    """``(N, S)`` distance to the nearest intersection with ``t > t_min`` (report §5).

    The textbook quadratic ``a t^2 + 2 b t + c = 0`` in float64, which is
    plenty at the scales the tests use (|oc| of a few units).
    """
    o = np.broadcast_to(o, d.shape)[:, None, :]
    oc = o - center[None]
    dd = d[:, None, :]
    a = np.sum(dd * dd, -1)
    b = np.sum(oc * dd, -1)
    c = np.sum(oc * oc, -1) - radius[None] ** 2
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    near, far = (-b - root) / a, (-b + root) / a
    t = np.where(near > t_min, near, np.where(far > t_min, far, np.inf))
    return np.where(disc >= 0, t, np.inf)


def primitive_distances(scene: Scene, o: np.ndarray, d: np.ndarray, t_min: float = 0.0) -> np.ndarray:
    """``(N, T + S)`` distances to every primitive, triangles first."""
    parts = [triangle_distances(o, d, scene.triangles, t_min)]
    if len(scene.sphere_radius):
        parts.append(sphere_distances(o, d, scene.sphere_center, scene.sphere_radius, t_min))
    return np.concatenate(parts, axis=1)


class Hits(NamedTuple):
    """The surface record of a batch of ``N`` rays.

    ``t (N,)`` (``inf`` on a miss), ``prim (N,)`` (-1 on a miss), ``point (N, 3)``,
    ``normal (N, 3)`` unit and facing the incoming ray, ``geometric_normal (N, 3)``
    unit as stored (outward for spheres), ``material (N,)`` (-1 on a miss),
    ``hit (N,)`` bool.
    """

    t: np.ndarray
    prim: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    geometric_normal: np.ndarray
    material: np.ndarray
    hit: np.ndarray


def triangle_normals(tris: np.ndarray) -> np.ndarray:
    """``(T, 3)`` unit geometric normals ``normalize(cross(v2 - v0, v1 - v0))``."""
    n = np.cross(tris[:, 2] - tris[:, 0], tris[:, 1] - tris[:, 0])
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def closest_hits(scene: Scene, o: np.ndarray, d: np.ndarray, t_min: float = 0.0) -> Hits:
    """Nearest primitive along each ray ``o + t d`` and its surface record."""
    dist = primitive_distances(scene, o, d, t_min)
    prim = np.argmin(dist, axis=1)
    t = dist[np.arange(len(d)), prim]
    hit = np.isfinite(t)
    prim = np.where(hit, prim, -1)
    point = np.broadcast_to(o, d.shape) + np.where(hit, t, 0.0)[:, None] * d
    n_tri = len(scene.triangles)
    normal = np.zeros_like(d)
    is_tri = hit & (prim < n_tri)
    normal[is_tri] = triangle_normals(scene.triangles)[prim[is_tri]]
    is_sph = hit & (prim >= n_tri)
    s = prim[is_sph] - n_tri
    normal[is_sph] = (point[is_sph] - scene.sphere_center[s]) / scene.sphere_radius[s][:, None]  # eq. 6
    normal[hit] /= np.linalg.norm(normal[hit], axis=-1, keepdims=True)
    facing = np.where((np.sum(normal * d, -1) > 0)[:, None], -normal, normal)
    material = np.where(hit, scene.primitive_material[np.maximum(prim, 0)], -1)
    return Hits(t, prim, point, facing, normal, material, hit)


def occluded(scene: Scene, o: np.ndarray, d: np.ndarray, t_max: np.ndarray) -> np.ndarray:
    """``(N,)`` whether any primitive lies on ``o + t d`` with ``0 < t < t_max``."""
    return np.any(primitive_distances(scene, o, d) < t_max[:, None], axis=1)


#: Relative offset of shadow-ray origins along the facing normal. Float64 hit
#: points are off by ~1e-16 relative, so 1e-9 clears the surface by seven
#: orders of magnitude and moves shadow boundaries by nothing visible.
OFFSET_EPS = 1e-9


def offset_origin(point: np.ndarray, normal: np.ndarray, side: float = 1.0) -> np.ndarray:
    """Origin for a secondary ray leaving ``point`` on the ``side`` that ``normal`` points to."""
    scale = np.maximum(np.max(np.abs(point), axis=-1), 1.0)
    return point + (side * OFFSET_EPS * scale)[:, None] * normal


# --------------------------------------------------------------------------
# Shading (report §2, §4)
# --------------------------------------------------------------------------


def direct_light(scene: Scene, hits: Hits, shadows: bool = True) -> np.ndarray:
    """``(N, 3)`` eq. 4, ``D = P max(r.n, 0) / (4 pi r^2)``; ``D = 0`` in shadow (§4.2)."""
    to_light = scene.light_position - hits.point
    r2 = np.sum(to_light * to_light, -1)
    cos = np.maximum(np.sum(to_light * hits.normal, -1) / np.sqrt(r2), 0.0)
    D = scene.light_power[None] * (cos / (4 * np.pi * r2))[:, None]
    if shadows:
        origin = offset_origin(hits.point, hits.normal)
        to_light = scene.light_position - origin
        dist = np.linalg.norm(to_light, axis=-1)
        blocked = occluded(scene, origin, to_light / dist[:, None], dist)
        D = np.where(blocked[:, None], 0.0, D)
    return D


def diffuse_colour(scene: Scene, hits: Hits, shading: str = "direct", shadows: bool = True) -> np.ndarray:
    """``(N, 3)`` colour of diffuse hits: ``rho`` (flat, fig. 2) or ``rho (D + N)`` (eq. 5)."""
    rho = scene.albedo[np.maximum(hits.material, 0)]
    if shading == "flat":
        return rho
    if shading != "direct":
        raise ValueError(f"shading: {shading!r} is not 'flat' or 'direct'")
    return rho * (direct_light(scene, hits, shadows) + scene.ambient[None])


def radiance(scene: Scene, o: np.ndarray, d: np.ndarray, shading: str = "direct", shadows: bool = True) -> np.ndarray:
    """``(N, 3)`` colour of rays ``o + t d``; the void colour where nothing is hit."""
    hits = closest_hits(scene, o, d)
    kinds = {scene.materials[m].kind for m in np.unique(hits.material[hits.hit])}
    if kinds - {"diffuse"}:
        raise NotImplementedError(f"materials {sorted(kinds - {'diffuse'})} need the recursive variant")
    colour = diffuse_colour(scene, hits, shading, shadows)
    return np.where(hits.hit[:, None], colour, scene.void[None])


def render(
    scene: Scene, camera: Camera, shading: str = "direct", shadows: bool = True, offset=(0.5, 0.5)
) -> np.ndarray:
    """``(H, W, 3)`` float64 linear RGB, one ray per pixel through ``offset`` (the centre)."""
    o, d = pixel_rays(camera, offset)
    return radiance(scene, o, d, shading, shadows).reshape(camera.height, camera.width, 3)


def ambiguous_pixels(
    scene: Scene,
    camera: Camera,
    shading: str = "direct",
    shadows: bool = True,
    *,
    delta: float = 1 / 64,
    tol: float = 1e-2,
) -> np.ndarray:
    """``(H, W)`` bool: pixels whose colour jumps by more than ``tol`` when the
    ray moves ``delta`` pixels left, right, up or down from the centre.

    These are the pixels on a silhouette, a crease between two colours or a
    shadow boundary, where a float32 renderer may rightly land on either side:
    its rays are off by ~1e-7 relative, and its shadow-ray origins are offset
    from the surface by ~1e-4 of the scene size, which moves a shadow boundary
    by up to about 1/100 pixel at 64x64. Pixel centres that lie exactly on an
    edge (the room's corner diagonals at even image sizes) are ties that no
    precision resolves.
    """
    centre = render(scene, camera, shading, shadows)
    mask = np.zeros(centre.shape[:2], bool)
    for dx, dy in ((delta, 0.0), (-delta, 0.0), (0.0, delta), (0.0, -delta)):
        moved = render(scene, camera, shading, shadows, offset=(0.5 + dx, 0.5 + dy))
        mask |= np.max(np.abs(moved - centre), axis=-1) > tol
    return mask
