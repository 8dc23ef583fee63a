"""Scene description: frozen pytrees of structure-of-arrays.

A :class:`Scene` holds one table per primitive kind (triangles, spheres), a
material table and the light. Array fields are traced, so moving a light or
changing a colour reuses the compiled kernel; everything that changes the
program (how many primitives there are, which material kinds occur) is static:
array *shapes* are static in JAX anyway, and material kinds are a tuple of
strings stored as pytree aux data.

Build scenes with :func:`make_scene`, which validates its input with NumPy and
raises :class:`SceneError` naming the bad field; the jitted core assumes valid
input.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ._types import Array

class SceneError(ValueError):
    """A scene description that cannot be rendered; the message names the field."""


def pytree_dataclass(cls=None, *, static: Sequence[str] = ()):
    """Register a frozen dataclass as a pytree with the given static fields."""

    def wrap(cls):
        cls = dataclass(frozen=True)(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        data = [n for n in names if n not in static]
        return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=list(static))

    return wrap(cls) if cls is not None else wrap


@pytree_dataclass
class Triangles:
    """``T`` triangles as an indexed mesh: shared vertices and faces that name them.

    Attributes:
      points: ``(V, 3)`` float32 vertex positions in world space.
      faces: ``(T, 3)`` int32, ``faces[i, k]`` is the row of ``points`` holding
        vertex ``v_k`` of triangle ``i``.
      material: ``(T,)`` int32 row of the material table.
      normals: ``None``, or ``(V, 3)`` float32 unit vertex normals (smooth
        shading, from loaded meshes); whether there are any is static.
      uvs: ``None``, or ``(V, 2)`` float32 texture coordinates.
    """

    points: Array
    faces: Array
    material: Array
    normals: "Array | None" = None
    uvs: "Array | None" = None

    @property
    def count(self) -> int:
        """Number of triangles ``T`` (static)."""
        return self.faces.shape[0]

    @property
    def vertices(self) -> Array:
        """``(T, 3, 3)``: ``vertices[i, k]`` is vertex ``v_k`` of triangle ``i`` (a gather of ``points``)."""
        return self.points[self.faces]

    @property
    def normal(self) -> Array:
        """``(T, 3)`` geometric normals, ``normalize(cross(v2 - v0, v1 - v0))``."""
        v = self.vertices
        v0, v1, v2 = (v[:, k] for k in range(3))
        n = jnp.cross(v2 - v0, v1 - v0)
        return n / jnp.linalg.norm(n, axis=-1, keepdims=True)


def index_triangles(tris: np.ndarray, group=None) -> tuple[np.ndarray, np.ndarray]:
    """``(T, 3, 3)`` triangle soup as ``(points (V, 3), faces (T, 3))``, equal corners shared.

    Corners are merged only when all three coordinates are bit-for-bit equal,
    so ``points[faces]`` gives back exactly ``tris``, and only within one
    ``group (T,)`` (the material rows): a light's fixture and the ceiling
    round it touch but stay separate surfaces, so moving one
    (:func:`jaxrt.lights.move_area_light`) leaves the other where it was.
    """
    flat = np.ascontiguousarray(tris.reshape(-1, 3))
    if not len(flat):
        return flat.reshape(0, 3), np.zeros((0, 3), np.int64)
    g = np.zeros(len(tris)) if group is None else np.asarray(group, np.float64)
    keyed = np.concatenate([np.repeat(g, 3)[:, None], flat.astype(np.float64)], axis=1)
    unique, inverse = np.unique(keyed, axis=0, return_inverse=True)
    return unique[:, 1:].astype(tris.dtype), inverse.reshape(-1, 3)


@pytree_dataclass
class Spheres:
    """``S`` spheres: ``center (S, 3)``, ``radius (S,)``, ``material (S,)`` int32."""

    center: Array
    radius: Array
    material: Array

    @property
    def count(self) -> int:
        """Number of spheres ``S`` (static)."""
        return self.center.shape[0]


@pytree_dataclass(static=("kinds",))
class Materials:
    """The material table, one row per material.

    Attributes:
      params: ``name -> (M,)`` or ``(M, 3)`` float32: every parameter of every
        registered kind (:mod:`jaxrt.materials`), one column per number; a row
        whose kind does not read a parameter holds its default.
      kinds: static tuple of kind names, one per row (see
        :data:`jaxrt.materials.KINDS`).
    """

    params: dict
    kinds: tuple[str, ...] = field(default=())

    @property
    def count(self) -> int:
        """Number of material rows ``M`` (static)."""
        return len(self.kinds)

    # The report's parameters by name (every registered kind's parameter is in ``params``).
    albedo = property(lambda self: self.params["albedo"], doc="``(M, 3)`` linear RGB reflectance ``rho``.")
    ior = property(lambda self: self.params["ior"], doc="``(M,)`` index of refraction (glass kinds).")
    reflectance = property(lambda self: self.params["reflectance"], doc="``(M,)`` semi-specular ``r`` (eq. 13).")
    absorption = property(lambda self: self.params["absorption"], doc="``(M,)`` share lost entering glass.")

    def replace(self, kinds: tuple[str, ...] | None = None, **params) -> "Materials":
        """The table with some parameter columns (``albedo=...``, ``reflectance=...``) or the kinds replaced."""
        unknown = set(params) - set(self.params)
        if unknown:
            raise SceneError(f"materials: unknown parameter {sorted(unknown)[0]!r}; use one of {', '.join(self.params)}")
        return Materials({**self.params, **params}, self.kinds if kinds is None else tuple(kinds))

    def has(self, *kinds: str) -> bool:
        """Whether any row has one of ``kinds`` (a static, trace-time fact)."""
        return any(k in kinds for k in self.kinds)

    def rows(self, kind: str) -> list[int]:
        """The rows of kind ``kind`` (static)."""
        return [i for i, k in enumerate(self.kinds) if k == kind]

    def is_kind(self, *kinds: str) -> Array:
        """``(M,)`` bool constant: which rows have one of ``kinds``."""
        return jnp.asarray([k in kinds for k in self.kinds], dtype=bool)

    def param_table(self) -> Array:
        """``(M, K)`` float32: the parameters side by side, in :func:`jaxrt.materials.columns` order."""
        from . import materials

        cols = []
        for name, (_, size) in materials.columns().items():
            a = self.params[name]
            cols.append(a.reshape(a.shape[0], size))
        return jnp.concatenate(cols, axis=1)


@pytree_dataclass
class PointLight:
    """A point light: ``position (3,)`` world space, ``power (3,)`` RGB (the report's ``P``)."""

    position: Array
    power: Array


@pytree_dataclass
class Scene:
    """Everything the renderer needs besides the camera and the settings.

    Attributes:
      triangles: the :class:`Triangles` table.
      spheres: the :class:`Spheres` table.
      materials: the :class:`Materials` table.
      light: the :class:`PointLight`.
      ambient: ``(3,)`` the report's indirect illumination constant ``N`` (eq. 5).
      void: ``(3,)`` colour of a ray that leaves the scene.
      area_light: ``None``, or a :class:`jaxrt.lights.AreaLight` that replaces
        the point light for direct light (§11); whether there is one is static.
      bvh: ``None``, or a :class:`jaxrt.accel.bvh.BVH` over the triangles
        (built by :func:`make_scene` for large scenes; ``kernel="auto"`` uses it).
      textures: ``None``, or :class:`jaxrt.textures.Textures` bound to material
        parameters (:func:`jaxrt.textures.with_textures`); whether there are any is static.
    """

    triangles: Triangles
    spheres: Spheres
    materials: Materials
    light: PointLight
    ambient: Array
    void: Array
    area_light: "object | None" = None
    bvh: "object | None" = None
    textures: "object | None" = None

    @property
    def has_spheres(self) -> bool:
        """Whether the scene has any sphere (static: no sphere test is compiled without)."""
        return self.spheres.count > 0

    @property
    def scale(self) -> float:
        """Half the extent of the geometry's bounding box (a static, host-side number)."""
        pts = [np.asarray(self.triangles.points)]
        if self.has_spheres:
            c = np.asarray(self.spheres.center)
            r = np.asarray(self.spheres.radius)[:, None]
            pts += [c - r, c + r]
        pts = np.concatenate(pts)
        return float(np.max(pts.max(0) - pts.min(0)) / 2) if len(pts) else 1.0

    def replace(self, **changes) -> "Scene":
        """A copy with some fields replaced (``scene.replace(light=...)``); the scene is frozen."""
        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------
# Validated construction (errors at the edge)
# --------------------------------------------------------------------------


#: float32's largest finite value: the renderer computes in float32, so a
#: number that is finite in float64 but not after the cast gives NaN pixels.
FLOAT32_MAX = float(np.finfo(np.float32).max)
#: Scene sizes (bounding-box extent, or the largest coordinate) outside this
#: range in world units get a warning: float32 hits lose their meaning there
#: (the renderer is tested from 1e-4 to 1e4 units).
EXTENT_RANGE = (1e-6, 1e7)


def real_numbers(name: str, value, fix: str) -> np.ndarray:
    """``value`` as a float64 array, refusing what NumPy would quietly convert:
    text (``"1.5"``, ``"nan"``, ``"True"``) and booleans."""
    text = f"{name}: expected numbers, got {value!r}; {fix}"
    if isinstance(value, (str, bytes)):
        raise SceneError(text)
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise SceneError(text) from None
    if arr.dtype.kind == "O":  # mixed Python objects: numbers only
        if any(isinstance(x, (str, bytes, bool, np.bool_)) for x in arr.reshape(-1)):
            raise SceneError(text)
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError):
            raise SceneError(text) from None
    if arr.dtype.kind not in "iuf":  # booleans, text, complex numbers, dates
        raise SceneError(text)
    return arr.astype(np.float64)


def _float32_finite(name: str, arr: np.ndarray, fix: str = "rescale the scene", index: bool = True) -> None:
    """Refuse values that are finite but overflow float32 (``1e39``)."""
    with np.errstate(over="ignore"):
        bad = ~np.isfinite(arr.astype(np.float32))
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f"{name}{list(idx)}" if index and idx else name
        raise SceneError(f"{where} is {arr[idx]:g}, beyond float32's range (±{FLOAT32_MAX:.3g}) "
                         f"in which jaxrt renders; {fix}")


def _as_float_array(name: str, value, shape_tail: tuple[int, ...], fix: str) -> np.ndarray:
    arr = real_numbers(name, value, fix)
    if arr.ndim != 1 + len(shape_tail) and not (arr.size == 0):
        raise SceneError(
            f"{name}: expected shape (n, {', '.join(map(str, shape_tail))}), got {arr.shape}; {fix}"
        )
    if arr.size == 0:
        arr = arr.reshape((0,) + shape_tail)
    if arr.shape[1:] != shape_tail:
        raise SceneError(
            f"{name}: expected shape (n, {', '.join(map(str, shape_tail))}), got {arr.shape}; {fix}"
        )
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise SceneError(f"{name}{list(idx)} is {arr[idx]}; every value must be finite. {fix}")
    _float32_finite(name, arr)
    return arr


def _vec3(name: str, value, *, nonnegative: bool = False) -> np.ndarray:
    try:
        arr = real_numbers(name, value, "")
    except SceneError:
        raise SceneError(f"{name}: expected three numbers, got {value!r}") from None
    if arr.shape != (3,):
        raise SceneError(f"{name}: expected three numbers, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise SceneError(f"{name}: {arr.tolist()} is not finite; give three finite numbers")
    _float32_finite(name, arr, "use values below that", index=False)
    if nonnegative and (arr < 0).any():
        raise SceneError(f"{name}: {arr.tolist()} has a negative component; use values >= 0")
    return arr


def _scalar(name: str, value, fix: str) -> float:
    """One real number (not text, not a boolean), finite in float32."""
    if isinstance(value, (str, bytes, bool, np.bool_)) or not np.ndim(value) == 0:
        raise SceneError(f"{name}: expected a number, got {value!r}; {fix}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SceneError(f"{name}: expected a number, got {value!r}; {fix}") from None
    with np.errstate(over="ignore"):
        if not np.isfinite(np.float32(v)):
            raise SceneError(f"{name}: {v:g} is not a finite float32 number; {fix}")
    return v


def _check_extent(tris: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> None:
    """Warn when float32 cannot resolve the scene: too large, too small, or far from the origin."""
    pts = np.concatenate([tris.reshape(-1, 3), centers - radii[:, None], centers + radii[:, None]])
    extent = float(np.max(pts.max(0) - pts.min(0)))
    reach = float(np.max(np.abs(pts)))
    lo, hi = EXTENT_RANGE
    if extent < lo or max(extent, reach) > hi:
        import warnings

        what = f"coordinates up to {reach:.3g}" if reach > hi and extent <= hi else f"extent {extent:.3g}"
        warnings.warn(
            f"scene: {what} world units; float32 hits are meaningless at that scale "
            f"(keep scenes between {lo:g} and {hi:g} units); rescale the scene, e.g. to about 1 to 1000 units",
            stacklevel=3,
        )


#: Triangle count from which :func:`make_scene` builds a BVH by default. Measured
#: with ``benchmarks/bvh.py`` (the course box plus an icosphere): at 1 310
#: triangles the BVH already takes about half the brute-force frame time, at
#: 110 brute force is far ahead (docs/benchmarks.md).
BVH_MIN_TRIANGLES = 1024


def make_material(kind: str = "diffuse", albedo=(0.75, 0.75, 0.75), **params) -> dict:
    """One material row as a plain dict (validated by :func:`make_scene`).

    ``kind`` is a registered material (:data:`jaxrt.materials.KINDS`); the
    other keywords are its parameters (e.g. ``ior``, ``reflectance``,
    ``absorption``, ``alpha``) or a named preset of its kind (conductors'
    ``metal="gold"``, see ``docs/materials.md``); left out, a parameter takes
    its default.
    """
    return dict(kind=kind, albedo=albedo, **params)


def _expand_presets(i: int, kind: str, m: Mapping) -> dict:
    """Row ``m`` with its kind's named presets (e.g. ``metal="gold"``) replaced by their
    parameters; parameters the row gives itself win."""
    from . import materials as registry

    out = dict(m)
    for field_name, named in registry.get(kind).presets.items():
        if field_name not in out:
            continue
        choice = out.pop(field_name)
        if not isinstance(choice, str) or choice not in named:
            raise SceneError(f"materials[{i}].{field_name}: unknown {field_name} {choice!r}; "
                             f"use one of {', '.join(named)}")
        out = {**named[choice], **out}
    return out


def material_rows(materials: Sequence[dict]) -> tuple[tuple[str, ...], dict]:
    """Validate material rows against the registry: ``(kinds, name -> float64 array)``."""
    from . import materials as registry

    if not materials:
        raise SceneError("materials: the scene needs at least one material; add make_material()")
    declared = registry.params()
    kinds, values = [], {name: [] for name in declared}
    for i, m in enumerate(materials):
        if not isinstance(m, Mapping):
            raise SceneError(f"materials[{i}]: expected a dict from make_material(), got {m!r}")
        kind = m.get("kind", "diffuse")
        if not isinstance(kind, str) or kind not in registry.REGISTRY:
            raise SceneError(
                f"materials[{i}].kind: unknown material {kind!r}; use one of {', '.join(registry.KINDS)}"
            )
        kinds.append(kind)
        m = _expand_presets(i, kind, m)
        own = {p.name for p in registry.get(kind).params}
        for key in sorted(m, key=str):  # a misspelt key would otherwise be ignored and its default used
            if key != "kind" and key not in declared:
                raise SceneError(f"materials[{i}]: unknown field {key!r}; a {kind} material has kind"
                                 f"{''.join(', ' + p for p in sorted(own | set(registry.get(kind).presets)))}")
        for name, p in declared.items():
            field_name = f"materials[{i}].{name}"
            raw = m.get(name, p.default)
            if p.size == 3:
                v = _vec3(field_name, raw, nonnegative=p.lo >= 0)
                if (v > p.hi).any():
                    raise SceneError(f"{field_name}: {v.tolist()} has a component above {p.hi:g}; "
                                     f"{p.fix or f'use values in [{p.lo:g}, {p.hi:g}]'}")
            else:
                fix = "use an index of refraction >= 1, e.g. 1.52" if name == "ior" else (
                    p.fix or f"use a number in [{p.lo}, {p.hi}]")
                v = _scalar(field_name, raw, fix)
                if name == "ior" and v < p.lo:
                    raise SceneError(f"{field_name}: {v} is not an index of refraction; use a value >= 1")
                if not (p.lo <= v <= p.hi):
                    raise SceneError(f"{field_name}: {v} is outside [{p.lo}, {p.hi}]; {p.fix or 'use a fraction'}")
            values[name].append(v)
    return tuple(kinds), {k: np.asarray(v, np.float64) for k, v in values.items()}


def make_scene(
    *,
    triangles=None,
    triangle_material=None,
    meshes=(),
    spheres_center=None,
    spheres_radius=None,
    spheres_material=None,
    materials: Sequence[dict],
    light_position=(0.0, -0.5, -0.7),
    light_power=(14.0, 14.0, 14.0),
    ambient=(0.5, 0.5, 0.5),
    void=(0.0, 0.0, 0.0),
    bvh: bool | None = None,
) -> Scene:
    """Validate plain Python/NumPy data and build a :class:`Scene`.

    Args:
      triangles: ``(T, 3, 3)`` vertices, or ``None`` for none.
      triangle_material: ``(T,)`` material row per triangle.
      meshes: ``(mesh, material)`` pairs, a :class:`jaxrt.meshes.Mesh` (e.g.
        from :func:`jaxrt.meshes.load_mesh`) and the material row of all its
        faces (or a ``(F,)`` array of rows); their triangles follow
        ``triangles``, and their vertex normals and UVs are kept.
      spheres_center: ``(S, 3)`` sphere centres, or ``None`` for none.
      spheres_radius: ``(S,)`` radii, each > 0.
      spheres_material: ``(S,)`` material row per sphere.
      materials: rows from :func:`make_material`.
      light_position: ``(3,)`` the point light's position (world units).
      light_power: ``(3,)`` its RGB power ``P``.
      ambient: ``(3,)`` the indirect constant ``N`` (eq. 5).
      void: ``(3,)`` the colour of a ray that leaves the scene.
      bvh: build a bounding volume hierarchy over the triangles (``None``:
        when there are at least :data:`BVH_MIN_TRIANGLES`).

    Raises:
      SceneError: naming the field and the fix, for NaN or infinite numbers,
        wrong shapes, degenerate triangles, non-positive radii, unknown material
        kinds, out-of-range material ids and unphysical material parameters.
    """
    kinds, params = material_rows(materials)
    n_mat = len(kinds)

    def _ids(name, value, count):
        ids = np.zeros((count,), np.int64) if value is None else np.asarray(value)
        if ids.shape != (count,):
            raise SceneError(f"{name}: expected {count} material ids, got shape {ids.shape}")
        if not np.issubdtype(ids.dtype, np.integer):
            raise SceneError(f"{name}: material ids must be integers, got {ids.dtype}")
        if count and (ids.min() < 0 or ids.max() >= n_mat):
            raise SceneError(
                f"{name}: material id {int(ids.max() if ids.max() >= n_mat else ids.min())} "
                f"is out of range; the table has {n_mat} materials (0..{n_mat - 1})"
            )
        return ids

    tris = _as_float_array(
        "triangles", np.zeros((0, 3, 3)) if triangles is None else triangles, (3, 3),
        "give vertices as (T, 3, 3) finite numbers",
    )
    if len(tris):
        # On the float32 vertices the renderer sees: distinct in float64 is not enough.
        t32 = tris.astype(np.float32).astype(np.float64)
        area2 = np.linalg.norm(np.cross(t32[:, 2] - t32[:, 0], t32[:, 1] - t32[:, 0]), axis=-1)
        size = np.max(np.abs(t32), axis=(1, 2)) + 1e-30
        degenerate = area2 <= 1e-12 * size**2
        if degenerate.any():
            i = int(np.argmax(degenerate))
            raise SceneError(
                f"triangles[{i}]: degenerate triangle (zero area in float32, vertices {tris[i].tolist()}); "
                "remove it or move a vertex"
            )
    tri_mat = _ids("triangle_material", triangle_material, len(tris))
    soup_points, soup_faces = index_triangles(tris.astype(np.float32), tri_mat)
    parts = [(soup_points, soup_faces, None, None)]
    mats = [tri_mat]
    for j, item in enumerate(meshes):
        from .meshes import Mesh, MeshError, validate as validate_mesh  # only a scene with meshes needs them

        try:
            mesh, mat = item
        except (TypeError, ValueError):
            raise SceneError(f"meshes[{j}]: expected a (Mesh, material id) pair, got {item!r}") from None
        if not isinstance(mesh, Mesh):
            raise SceneError(f"meshes[{j}]: expected a jaxrt.meshes.Mesh (from load_mesh), got {type(mesh).__name__}")
        try:
            mesh = validate_mesh(mesh)
        except MeshError as e:
            raise SceneError(f"meshes[{j}]: {e}") from None
        _as_float_array(f"meshes[{j}].vertices", mesh.vertices, (3,), "repair or rescale the mesh")
        ids = np.full(len(mesh.faces), mat) if np.ndim(mat) == 0 else np.asarray(mat)
        ids = _ids(f"meshes[{j}] material", ids, len(mesh.faces))
        v32 = mesh.vertices.astype(np.float32)
        corners = v32.astype(np.float64)[mesh.faces]
        area2 = np.linalg.norm(np.cross(corners[:, 2] - corners[:, 0], corners[:, 1] - corners[:, 0]), axis=-1)
        flat = area2 <= 1e-12 * (np.max(np.abs(corners), axis=(1, 2)) + 1e-30) ** 2
        faces = mesh.faces
        if flat.any():  # real models have slivers; they can never be hit, so leave them out
            import warnings

            warnings.warn(f"meshes[{j}] ({mesh.name}): {int(flat.sum())} of {len(flat)} triangles have no "
                          "area in float32 and are left out", stacklevel=2)
            faces, ids = faces[~flat], ids[~flat]
            if not len(faces):
                raise SceneError(f"meshes[{j}] ({mesh.name}): every triangle has zero area; check its scale")
        mats.append(ids)
        parts.append((v32, faces, mesh.normals, mesh.uvs))
    if len(parts) > 1:
        offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
        points = np.concatenate([p[0] for p in parts]).astype(np.float32)
        faces = np.concatenate([p[1] + o for p, o in zip(parts, offsets)])
        tri_mat = np.concatenate(mats)
        normals = uvs = None
        if any(p[2] is not None for p in parts):  # zero rows: shade those faces flat
            normals = np.concatenate([p[2] if p[2] is not None else np.zeros((len(p[0]), 3)) for p in parts])
        if any(p[3] is not None for p in parts):
            uvs = np.concatenate([p[3] if p[3] is not None else np.zeros((len(p[0]), 2)) for p in parts])
        tris = points.astype(np.float64)[faces]
    else:
        points, faces, normals, uvs = soup_points, soup_faces, None, None

    centers = _as_float_array(
        "spheres_center", np.zeros((0, 3)) if spheres_center is None else spheres_center, (3,),
        "give centres as (S, 3) finite numbers",
    )
    radii = real_numbers("spheres_radius", np.zeros((0,)) if spheres_radius is None else spheres_radius,
                     "give one radius > 0 per sphere")
    if radii.shape != (len(centers),):
        raise SceneError(f"spheres_radius: expected {len(centers)} radii, got shape {radii.shape}")
    with np.errstate(over="ignore"):
        r32 = radii.astype(np.float32)  # what the renderer sees: 1e39 is inf, 1e-50 is 0
    if len(radii) and not (np.isfinite(r32).all() and (r32 > 0).all()):
        i = int(np.argmax(~(np.isfinite(r32) & (r32 > 0))))
        raise SceneError(f"spheres_radius[{i}] is {radii[i]}; a radius must be a finite number > 0, "
                         f"also in float32 (at most {FLOAT32_MAX:.3g}, not rounding to 0)")
    sph_mat = _ids("spheres_material", spheres_material, len(centers))
    if len(tris) + len(centers) == 0:
        raise SceneError("triangles/spheres: the scene is empty; add at least one primitive")
    _check_extent(tris, centers, radii)

    # device_put, not jnp.asarray: the latter compiles (or loads from the cache) a program per shape
    f32 = lambda x: jax.device_put(np.asarray(x, np.float32))  # noqa: E731
    i32 = lambda x: jax.device_put(np.asarray(x, np.int32))  # noqa: E731
    scene = Scene(
        triangles=Triangles(points=f32(points), faces=i32(faces), material=i32(tri_mat),
                            normals=None if normals is None else f32(normals),
                            uvs=None if uvs is None else f32(uvs)),
        spheres=Spheres(center=f32(centers), radius=f32(radii), material=i32(sph_mat)),
        materials=Materials(params={k: f32(v) for k, v in params.items()}, kinds=kinds),
        light=PointLight(
            position=f32(_vec3("light_position", light_position)),
            power=f32(_vec3("light_power", light_power, nonnegative=True)),
        ),
        ambient=f32(_vec3("ambient", ambient, nonnegative=True)),
        void=f32(_vec3("void", void, nonnegative=True)),
    )
    if bvh is None:
        bvh = len(faces) >= BVH_MIN_TRIANGLES
    if bvh and len(faces):
        from .accel.bvh import build

        scene = scene.replace(bvh=build(points[faces]))
    return scene


def add_meshes(scene: Scene, meshes, bvh: bool | None = None) -> Scene:
    """``scene`` with ``(mesh, material)`` pairs added: a :class:`jaxrt.meshes.Mesh` and a
    :func:`make_material` row each (validated as :func:`make_scene` does).

    Everything else (lights, the area light, ambient, void) is kept; a
    hierarchy is built as :func:`make_scene` would for the new triangle count.
    """
    mats = scene.materials
    rows = [dict(kind=kind, **{name: np.asarray(v[i]).tolist() for name, v in mats.params.items()})
            for i, kind in enumerate(mats.kinds)]
    pairs = []
    for mesh, material in meshes:
        pairs.append((mesh, len(rows)))
        rows.append(material)
    tri = scene.triangles
    sph = scene.spheres
    new = make_scene(
        triangles=np.asarray(tri.vertices, np.float64), triangle_material=np.asarray(tri.material),
        meshes=pairs, spheres_center=np.asarray(sph.center, np.float64),
        spheres_radius=np.asarray(sph.radius, np.float64), spheres_material=np.asarray(sph.material),
        materials=rows, light_position=np.asarray(scene.light.position, np.float64),
        light_power=np.asarray(scene.light.power, np.float64), ambient=np.asarray(scene.ambient, np.float64),
        void=np.asarray(scene.void, np.float64), bvh=bvh,
    )
    return new.replace(area_light=scene.area_light)
