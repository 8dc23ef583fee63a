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
from typing import Sequence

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
    """``T`` triangles.

    Attributes:
      vertices: ``(T, 3, 3)`` float32, ``vertices[i, k]`` is vertex ``v_k`` of
        triangle ``i`` in world space.
      material: ``(T,)`` int32 row of the material table.
    """

    vertices: Array
    material: Array

    @property
    def count(self) -> int:
        return self.vertices.shape[0]

    @property
    def normal(self) -> Array:
        """``(T, 3)`` geometric normals, ``normalize(cross(v2 - v0, v1 - v0))``."""
        v0, v1, v2 = (self.vertices[:, k] for k in range(3))
        n = jnp.cross(v2 - v0, v1 - v0)
        return n / jnp.linalg.norm(n, axis=-1, keepdims=True)


@pytree_dataclass
class Spheres:
    """``S`` spheres: ``center (S, 3)``, ``radius (S,)``, ``material (S,)`` int32."""

    center: Array
    radius: Array
    material: Array

    @property
    def count(self) -> int:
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
      triangles, spheres, materials, light: the tables above.
      ambient: ``(3,)`` the report's indirect illumination constant ``N`` (eq. 5).
      void: ``(3,)`` colour of a ray that leaves the scene.
      area_light: ``None``, or a :class:`jaxrt.lights.AreaLight` that replaces
        the point light for direct light (§11); whether there is one is static.
    """

    triangles: Triangles
    spheres: Spheres
    materials: Materials
    light: PointLight
    ambient: Array
    void: Array
    area_light: "object | None" = None

    @property
    def has_spheres(self) -> bool:
        return self.spheres.count > 0

    @property
    def scale(self) -> float:
        """Half the extent of the geometry's bounding box (a static, host-side number)."""
        pts = [np.asarray(self.triangles.vertices).reshape(-1, 3)]
        if self.has_spheres:
            c = np.asarray(self.spheres.center)
            r = np.asarray(self.spheres.radius)[:, None]
            pts += [c - r, c + r]
        pts = np.concatenate(pts)
        return float(np.max(pts.max(0) - pts.min(0)) / 2) if len(pts) else 1.0

    def replace(self, **changes) -> "Scene":
        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------
# Validated construction (errors at the edge)
# --------------------------------------------------------------------------


def _as_float_array(name: str, value, shape_tail: tuple[int, ...], fix: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError(f"{name}: expected numbers, got {value!r}; {fix}") from None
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
    return arr


def _vec3(name: str, value, *, nonnegative: bool = False) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError(f"{name}: expected three numbers, got {value!r}") from None
    if arr.shape != (3,):
        raise SceneError(f"{name}: expected three numbers, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise SceneError(f"{name}: {arr.tolist()} is not finite; give three finite numbers")
    if nonnegative and (arr < 0).any():
        raise SceneError(f"{name}: {arr.tolist()} has a negative component; use values >= 0")
    return arr


def make_material(kind: str = "diffuse", albedo=(0.75, 0.75, 0.75), **params) -> dict:
    """One material row as a plain dict (validated by :func:`make_scene`).

    ``kind`` is a registered material (:data:`jaxrt.materials.KINDS`); the
    other keywords are its parameters (e.g. ``ior``, ``reflectance``,
    ``absorption``); left out, a parameter takes its default.
    """
    return dict(kind=kind, albedo=albedo, **params)


def _material_rows(materials: Sequence[dict]) -> tuple[tuple[str, ...], dict]:
    """Validate material rows against the registry: ``(kinds, name -> float64 array)``."""
    from . import materials as registry

    if not materials:
        raise SceneError("materials: the scene needs at least one material; add make_material()")
    declared = registry.params()
    kinds, values = [], {name: [] for name in declared}
    for i, m in enumerate(materials):
        kind = m.get("kind", "diffuse")
        if kind not in registry.REGISTRY:
            raise SceneError(
                f"materials[{i}].kind: unknown material {kind!r}; use one of {', '.join(registry.KINDS)}"
            )
        kinds.append(kind)
        own = {p.name for p in registry.get(kind).params}
        for key in m:
            if key != "kind" and key not in declared:
                raise SceneError(f"materials[{i}].{key}: unknown parameter; {kind} takes "
                                 f"{', '.join(sorted(own)) or 'none'}")
        for name, p in declared.items():
            field_name = f"materials[{i}].{name}"
            raw = m.get(name, p.default)
            if p.size == 3:
                v = _vec3(field_name, raw, nonnegative=p.lo >= 0)
            else:
                try:
                    v = float(raw)
                except (TypeError, ValueError):
                    raise SceneError(f"{field_name}: expected a number, got {raw!r}") from None
                if name == "ior" and (not np.isfinite(v) or v < p.lo):
                    raise SceneError(f"{field_name}: {v} is not an index of refraction; use a value >= 1")
                if not (p.lo <= v <= p.hi):
                    raise SceneError(f"{field_name}: {v} is outside [{p.lo}, {p.hi}]; use a fraction")
            values[name].append(v)
    return tuple(kinds), {k: np.asarray(v, np.float64) for k, v in values.items()}


def make_scene(
    *,
    triangles=None,
    triangle_material=None,
    spheres_center=None,
    spheres_radius=None,
    spheres_material=None,
    materials: Sequence[dict],
    light_position=(0.0, -0.5, -0.7),
    light_power=(14.0, 14.0, 14.0),
    ambient=(0.5, 0.5, 0.5),
    void=(0.0, 0.0, 0.0),
) -> Scene:
    """Validate plain Python/NumPy data and build a :class:`Scene`.

    Args:
      triangles: ``(T, 3, 3)`` vertices, or ``None`` for none.
      triangle_material: ``(T,)`` material row per triangle.
      spheres_center, spheres_radius, spheres_material: ``(S, 3)``, ``(S,)``, ``(S,)``.
      materials: rows from :func:`make_material`.
      light_position, light_power: the point light (world units, RGB power).
      ambient: the indirect constant ``N``; ``void``: background colour.

    Raises:
      SceneError: naming the field and the fix, for NaN or infinite numbers,
        wrong shapes, degenerate triangles, non-positive radii, unknown material
        kinds, out-of-range material ids and unphysical material parameters.
    """
    kinds, params = _material_rows(materials)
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
        area2 = np.linalg.norm(np.cross(tris[:, 2] - tris[:, 0], tris[:, 1] - tris[:, 0]), axis=-1)
        size = np.max(np.abs(tris), axis=(1, 2)) + 1e-30
        degenerate = area2 <= 1e-12 * size**2
        if degenerate.any():
            i = int(np.argmax(degenerate))
            raise SceneError(
                f"triangles[{i}]: degenerate triangle (zero area, vertices {tris[i].tolist()}); "
                "remove it or move a vertex"
            )
    tri_mat = _ids("triangle_material", triangle_material, len(tris))

    centers = _as_float_array(
        "spheres_center", np.zeros((0, 3)) if spheres_center is None else spheres_center, (3,),
        "give centres as (S, 3) finite numbers",
    )
    radii = np.asarray(np.zeros((0,)) if spheres_radius is None else spheres_radius, np.float64)
    if radii.shape != (len(centers),):
        raise SceneError(f"spheres_radius: expected {len(centers)} radii, got shape {radii.shape}")
    if len(radii) and not (np.isfinite(radii).all() and (radii > 0).all()):
        i = int(np.argmax(~(np.isfinite(radii) & (radii > 0))))
        raise SceneError(f"spheres_radius[{i}] is {radii[i]}; a radius must be a finite number > 0")
    sph_mat = _ids("spheres_material", spheres_material, len(centers))
    if len(tris) + len(centers) == 0:
        raise SceneError("triangles/spheres: the scene is empty; add at least one primitive")

    f32 = lambda x: jnp.asarray(np.asarray(x, np.float32))  # noqa: E731
    i32 = lambda x: jnp.asarray(np.asarray(x, np.int32))  # noqa: E731
    return Scene(
        triangles=Triangles(vertices=f32(tris), material=i32(tri_mat)),
        spheres=Spheres(center=f32(centers), radius=f32(radii), material=i32(sph_mat)),
        materials=Materials(params={k: f32(v) for k, v in params.items()}, kinds=kinds),
        light=PointLight(
            position=f32(_vec3("light_position", light_position)),
            power=f32(_vec3("light_power", light_power, nonnegative=True)),
        ),
        ambient=f32(_vec3("ambient", ambient, nonnegative=True)),
        void=f32(_vec3("void", void, nonnegative=True)),
    )
