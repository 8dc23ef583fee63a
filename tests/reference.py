"""An independent float64 NumPy renderer of the report's §2-§5 and §7-§10, for the tests.

Written from ``/work/shared/reference/cornell-box.md`` alone: it builds its own
Cornell box from the vertex table, its own pinhole rays, intersects with
Cramer's rule and the textbook quadratic in float64, and shades with eq. 4-5.
It imports nothing from ``jaxrt``, so a test that compares the two checks
jaxrt's geometry, camera, intersection and shading at once.

The diffuse part is vectorised over rays with NumPy (``(N, 3)`` arrays); a
64x64 frame takes a fraction of a second. Functions take plain numbers, so a
test can feed it the camera, light, materials and sphere values of any jaxrt
preset.

The specular materials of §7-§10 (mirror, glass, smoked glass, glass with
reflection, semi-specular) are rendered by :func:`trace`, a plain Python
recursion over one ray, as the report describes it: find the hit, look at its
material, and return its colour from the colours of the reflected and
refracted rays. It has its own refraction (Snell's law split into tangential
and normal parts) and Fresnel (Hecht's amplitude coefficients) in float64.
:func:`radiance` refuses non-diffuse materials rather than silently shading
them diffuse; :func:`render_recursive` renders any of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable, NamedTuple, Sequence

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
    """One material: ``kind`` is ``"diffuse"`` or one of the recursive materials of
    §7-§10 (``mirror``, ``glass``, ``glass_fresnel``, ``semi_specular``).

    ``ior`` is the glass's refractive index (outside is air, 1.0);
    ``reflectance`` the semi-specular ``r`` of eq. 13, which weighs the local
    (diffuse) colour; ``absorption`` the fraction of refracted light lost each
    time a ray enters the glass (0.05 for the report's smoked glass).
    """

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
    surface_materials: dict[str, Material] | None = None,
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
      surface_materials: surface name -> :class:`Material`, replacing the
        diffuse material of that colour (``{"tall block": Material((1, 1, 1),
        "mirror")}`` is fig. 16's mirror block).
      spheres: ``(center (3,), radius, albedo (3,) or Material)`` per sphere.
      light_position, light_power, ambient, void: as in the lab.
    """
    colours = dict(SURFACE_COLOURS)
    colours.update(surface_colours or {})
    tris, names = cornell_box_triangles()
    unknown = set(surface_materials or {}) - set(SURFACE_NAMES)
    if unknown:
        raise ValueError(f"surface_materials: unknown surfaces {sorted(unknown)}")
    materials = [(surface_materials or {}).get(n, Material(tuple(map(float, colours[n])))) for n in SURFACE_NAMES]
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


def _cross(a, b):
    """Cross product over the last axis, by components (``np.cross`` is slow on small arrays)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def _triple(a, b, c):
    """Scalar triple product ``a . (b x c)`` = ``det[a, b, c]`` over the last axis.

    Written out by components: ``np.cross`` costs ~30 us a call on small
    arrays, and the recursive reference intersects one ray at a time.
    """
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    cx, cy, cz = c[..., 0], c[..., 1], c[..., 2]
    return ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)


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
    parallel = np.abs(det) <= 1e-12 * np.linalg.norm(_cross(e1, e2), axis=-1) * np.linalg.norm(d, axis=-1)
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
    n = _cross(tris[:, 2] - tris[:, 0], tris[:, 1] - tris[:, 0])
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
    normal[is_tri] = triangle_normals(scene.triangles[prim[is_tri]])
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


def diffuse_colour(
    scene: Scene, hits: Hits, shading: str = "direct", shadows: bool = True, model: str = "report"
) -> np.ndarray:
    """``(N, 3)`` colour of diffuse hits: ``rho`` (flat, fig. 2) or ``rho (D + N)`` (eq. 5).

    ``model="physical"`` is Lambert's ``rho D / pi + rho N``: ``D`` of eq. 4 is
    the irradiance of a point light of radiant intensity ``P / 4 pi``, and a
    Lambertian surface sends ``rho / pi`` of it per steradian.
    """
    rho = scene.albedo[np.maximum(hits.material, 0)]
    if shading == "flat":
        return rho
    if shading != "direct":
        raise ValueError(f"shading: {shading!r} is not 'flat' or 'direct'")
    if model not in ("report", "physical"):
        raise ValueError(f"model: {model!r} is not 'report' or 'physical'")
    D = direct_light(scene, hits, shadows)
    return rho * ((D / np.pi if model == "physical" else D) + scene.ambient[None])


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
    return edge_pixels(lambda offset: render(scene, camera, shading, shadows, offset), delta=delta, tol=tol)


def edge_pixels(render_at: Callable[[tuple[float, float]], np.ndarray], *, delta: float, tol: float) -> np.ndarray:
    """``(H, W)`` bool: where ``render_at(offset)`` (an ``(H, W, 3)`` image through
    ``offset`` in every pixel) changes by more than ``tol`` when the offset
    moves ``delta`` pixels left, right, up or down from the centre."""
    centre = render_at((0.5, 0.5))
    mask = np.zeros(centre.shape[:2], bool)
    for dx, dy in ((delta, 0.0), (-delta, 0.0), (0.0, delta), (0.0, -delta)):
        moved = render_at((0.5 + dx, 0.5 + dy))
        mask |= np.max(np.abs(moved - centre), axis=-1) > tol
    return mask


# --------------------------------------------------------------------------
# Specular materials (report §7, §8, §10): a plain recursion over one ray
# --------------------------------------------------------------------------

#: What :func:`trace` shades; anything else (an emitter) is refused.
RECURSIVE_KINDS = ("diffuse", "mirror", "glass", "glass_fresnel", "semi_specular")


@dataclass(frozen=True)
class Options:
    """How :func:`trace` shades and when it stops.

    ``shading``, ``shadows``: the diffuse leaf, as in :func:`diffuse_colour`.
    ``model="report"``: the leaf is ``rho (D + N)`` and glass with reflection
    (eq. 12) refracts the fraction ``cos^2`` of the refraction angle (eq. 8's
    number, in ``[0, 1]``); ``"physical"``: the leaf is Lambert's and glass
    refracts ``1 - R`` with ``R`` the exact unpolarised Fresnel reflectance.
    ``max_bounces``: a ray at depth ``> max_bounces`` (the camera ray has
    depth 0) returns the void colour, the report's "default value" (§7).
    ``min_weight``: a ray whose weight (its share of the pixel, the product
    of the branch weights from the camera ray) is below this is not traced.
    Reflected, refracted and shadow rays start at :func:`offset_origin`.
    """

    shading: str = "direct"
    shadows: bool = True
    model: str = "report"
    max_bounces: int = 10
    min_weight: float = 1e-4


#: ``visit(depth, weight)``: told of every ray :func:`trace` is asked for.
Visit = Callable[[int, float], None]


def mirror_direction(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Eq. 7: ``d - 2 (n . d) n`` for one direction ``d (3,)`` and unit normal ``n (3,)``."""
    return d - 2.0 * float(np.dot(n, d)) * n


class Interface(NamedTuple):
    """One ray meeting a glass boundary, seen from the side it comes from."""

    normal: np.ndarray  # (3,) unit, pointing back into the medium the ray travels in
    cos_i: float  # cosine of the incidence angle, in [0, 1]
    n1: float  # refractive index the ray travels in
    n2: float  # refractive index on the far side
    entering: bool  # the ray comes from the air into the glass


def interface(d: np.ndarray, outward: np.ndarray, ior: float) -> Interface:
    """The report's flip (§8): ``d . n > 0`` with the outward normal ``n`` means the
    ray is inside the glass, so the normal is turned round and the indices swap."""
    c = float(np.dot(d, outward))
    if c < 0:
        return Interface(outward, -c, 1.0, ior, True)
    return Interface(-outward, c, ior, 1.0, False)


def cos_transmitted(i: Interface) -> float | None:
    """Cosine of the refraction angle by Snell's law ``n1 sin t1 = n2 sin t2``;
    ``None`` under total internal reflection (``sin t2 > 1``)."""
    sin2_t = (i.n1 / i.n2) ** 2 * (1.0 - i.cos_i**2)
    if sin2_t > 1.0:
        return None
    return float(np.sqrt(1.0 - sin2_t))


def refracted_direction(d: np.ndarray, i: Interface, cos_t: float) -> np.ndarray:
    """Unit refracted direction: Snell's law on the two parts of ``d``.

    Along the surface, ``d``'s part (length ``sin t1``) is scaled by ``n1 / n2``
    (giving length ``sin t2``); across it, the ray goes on into the far side
    with the part ``cos t2``.
    """
    along_surface = d + i.cos_i * i.normal  # d minus its normal part (d . normal = -cos_i)
    return (i.n1 / i.n2) * along_surface - cos_t * i.normal


def fresnel_reflectance(i: Interface, cos_t: float | None) -> float:
    """Unpolarised reflectance of a smooth dielectric: the mean of ``|r_s|^2`` and
    ``|r_p|^2`` with Hecht's amplitude coefficients

    ``r_s = (n1 cos t1 - n2 cos t2) / (n1 cos t1 + n2 cos t2)``,
    ``r_p = (n2 cos t1 - n1 cos t2) / (n2 cos t1 + n1 cos t2)``;

    1 under total internal reflection.
    """
    if cos_t is None:
        return 1.0
    a, b = i.n1 * i.cos_i, i.n2 * cos_t
    c, e = i.n2 * i.cos_i, i.n1 * cos_t
    rs = ((a - b) / (a + b)) ** 2 if a + b > 0 else 1.0
    rp = ((c - e) / (c + e)) ** 2 if c + e > 0 else 1.0
    return 0.5 * (rs + rp)


def transmitted_fraction(i: Interface, cos_t: float | None, model: str) -> float:
    """The share of a glass hit's weight that refracts (eq. 12).

    ``"report"``: eq. 8's ``1 - eta^2 (1 - cos^2 t1)``, which is ``cos^2 t2``,
    taken as "the percentage of light refracted" as the report does, 0 under
    total internal reflection (so clamped to ``[0, 1]``); ``"physical"``:
    ``1 - R`` with the exact Fresnel ``R``.
    """
    if cos_t is None:
        return 0.0
    if model == "report":
        return min(max(cos_t * cos_t, 0.0), 1.0)
    if model == "physical":
        return 1.0 - fresnel_reflectance(i, cos_t)
    raise ValueError(f"model: {model!r} is not 'report' or 'physical'")


def _one(hits: Hits, k: int) -> Hits:
    """Ray ``k`` of a batch of hits, as a batch of one."""
    return Hits(*(a[k : k + 1] for a in hits))


def trace(
    scene: Scene,
    o: np.ndarray,
    d: np.ndarray,
    depth: int = 0,
    weight: float = 1.0,
    options: Options = Options(),
    visit: Visit | None = None,
) -> np.ndarray:
    """``(3,)`` colour of the ray ``o + t d``: the report's ``rho(I, v)`` (§7, §10).

    Args:
      o, d: origin ``(3,)`` and unit direction ``(3,)``, world units.
      depth: bounces before this ray (0 for a camera ray).
      weight: this ray's share of its pixel, in ``[0, 1]``: the product of the
        branch weights on the way from the camera ray. It does not scale the
        returned colour; it only decides, through ``options.min_weight``,
        which children are traced.
      options: see :class:`Options`.
      visit: if given, called as ``visit(depth, weight)`` for this ray.
    """
    if visit is not None:
        visit(depth, weight)
    if depth > options.max_bounces:
        return scene.void.copy()  # still going after max_bounces bounces (§7)
    hits = closest_hits(scene, o[None], d[None])
    if not hits.hit[0]:
        return scene.void.copy()
    return shade(scene, hits, d, depth, weight, options, visit)


def shade(
    scene: Scene,
    hit: Hits,
    d: np.ndarray,
    depth: int,
    weight: float,
    options: Options = Options(),
    visit: Visit | None = None,
) -> np.ndarray:
    """``(3,)`` colour of one hit ``hit`` (a batch of one) of a ray of direction
    ``d (3,)``, by its material; ``depth``, ``weight`` are the ray's (see :func:`trace`).

    * diffuse: the leaf, eq. 4-5 with shadows (:func:`diffuse_colour`);
    * mirror (§7): the colour of the reflected ray (eq. 7);
    * glass (§8, refraction only): the refracted ray's colour, times
      ``1 - absorption`` when the ray enters; under total internal reflection
      the reflected ray's colour;
    * glass_fresnel (eq. 12): ``T`` times the refracted colour (times
      ``1 - absorption`` on entering) plus ``1 - T`` times the reflected one,
      ``T`` from :func:`transmitted_fraction`;
    * semi_specular (eq. 13 as printed): ``r`` times the local colour plus
      ``1 - r`` times the reflected colour.
    """
    material = scene.materials[int(hit.material[0])]

    def local() -> np.ndarray:
        return diffuse_colour(scene, hit, options.shading, options.shadows, options.model)[0]

    def follow(direction: np.ndarray, normal: np.ndarray, side: float, share: float) -> np.ndarray:
        """``share`` times the colour of the child ray leaving on ``side`` of ``normal``;
        black, untraced, when the child's weight is 0 or below ``min_weight``."""
        child = weight * share
        if share <= 0.0 or child < options.min_weight:
            return np.zeros(3)
        origin = offset_origin(hit.point, normal[None], side)[0]
        return share * trace(scene, origin, direction, depth + 1, child, options, visit)

    facing = hit.normal[0]
    if material.kind == "diffuse":
        return local()
    if material.kind == "mirror":
        return follow(mirror_direction(d, facing), facing, +1.0, 1.0)
    if material.kind == "semi_specular":
        r = material.reflectance
        return r * local() + follow(mirror_direction(d, facing), facing, +1.0, 1.0 - r)
    if material.kind in ("glass", "glass_fresnel"):
        i = interface(d, hit.geometric_normal[0], material.ior)
        cos_t = cos_transmitted(i)
        kept = 1.0 - material.absorption if i.entering else 1.0  # smoked glass (§8)
        reflected = mirror_direction(d, i.normal)
        if material.kind == "glass":
            if cos_t is None:  # total internal reflection: all of it reflects
                return follow(reflected, i.normal, +1.0, 1.0)
            return follow(refracted_direction(d, i, cos_t), i.normal, -1.0, kept)
        T = transmitted_fraction(i, cos_t, options.model)
        colour = follow(reflected, i.normal, +1.0, 1.0 - T)
        if cos_t is not None:
            colour = colour + follow(refracted_direction(d, i, cos_t), i.normal, -1.0, T * kept)
        return colour
    raise NotImplementedError(f"material {material.kind!r}: the recursion knows {', '.join(RECURSIVE_KINDS)}")


def render_recursive(
    scene: Scene,
    camera: Camera,
    options: Options = Options(),
    offset=(0.5, 0.5),
    visit: Callable[[int, int, float], None] | None = None,
) -> np.ndarray:
    """``(H, W, 3)`` float64 image by :func:`trace`, one ray per pixel through ``offset``.

    The camera rays' first hits are found, and the diffuse ones shaded, for
    all pixels at once; each pixel that lands on a specular material is then
    followed by the plain recursion (:func:`shade`). ``visit(pixel, depth,
    weight)``, if given, is told of every ray, camera rays included.
    """
    o, d = pixel_rays(camera, offset)
    hits = closest_hits(scene, o, d)
    kinds = np.asarray([m.kind for m in scene.materials])[np.maximum(hits.material, 0)]
    colour = np.broadcast_to(scene.void, d.shape).copy()
    flat = hits.hit & (kinds == "diffuse")
    colour[flat] = diffuse_colour(scene, Hits(*(a[flat] for a in hits)), options.shading, options.shadows, options.model)
    for k in range(len(d)):
        if visit is not None:
            visit(k, 0, 1.0)
        if hits.hit[k] and not flat[k]:
            colour[k] = shade(scene, _one(hits, k), d[k], 0, 1.0, options, visit and partial(visit, k))
    return colour.reshape(camera.height, camera.width, 3)
