"""Mitsuba 3 scene files (XML, and ``load_dict``-style dicts) into jaxrt.

The file is read in three steps, each with its own errors that name the file
and line (or the dict key) and the fix:

1. **Parse** (:func:`parse_file`): XML through expat, which gives every
   element its line; ``<include>`` is expanded relative to the including
   file (a cycle is refused); ``<default>`` and the caller's parameters fill
   ``$name`` in attributes. A dict is turned into the same :class:`Plugin`
   tree (:func:`from_dict`).
2. **Interpret** (:class:`_Builder`): every plugin of the subset listed in
   ``docs/scene-files.md`` is mapped onto jaxrt's tables: shapes onto
   :class:`jaxrt.meshes.Mesh` triangles and spheres, BSDFs onto registered
   material kinds, emitters onto the point light, the area light and the void
   colour, the sensor onto a :class:`jaxrt.Camera`. A property jaxrt does not
   read is refused, never dropped, as Mitsuba itself refuses it.
3. **Build** through :func:`jaxrt.make_scene`, which validates the numbers.

Coordinates are taken as they are (jaxrt has no up axis of its own: the
camera's ``up`` says where up is); Mitsuba's point-light intensity ``I`` is
jaxrt's power ``P = 4 pi I``; colours are linear RGB.
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings

import numpy as np

from ..scene import SceneError
from ._plugins import IGNORED, SUPPORTED, Plugin, Props, SceneFileError, from_dict, numbers, parse_file
from ._plugins import look_at_matrix  # noqa: F401  (public here: a sensor's to_world, for scripts and tests)

#: Prefix of the ``<default>`` parameters that carry what Mitsuba has no word
#: for (the report's ambient term, shading model, settings, exact material rows).
EXTRA = "jaxrt_"
#: The grid that samples an area light read from a file without ``jaxrt_area_light``.
DEFAULT_GRID = (4, 4, True)
#: Mitsuba's ``hdrfilm`` default size.
FILM_DEFAULT = (768, 576)
#: Triangles of a ``disk`` (jaxrt has no disk primitive: it is tessellated).
DISK_SEGMENTS = 64
#: Named indices of refraction Mitsuba knows (its ``ior.h``), for ``int_ior``/``ext_ior``.
NAMED_IOR = {
    "vacuum": 1.0, "helium": 1.000036, "hydrogen": 1.000132, "air": 1.000277, "carbon dioxide": 1.00045,
    "water": 1.3330, "acetone": 1.36, "ethanol": 1.361, "carbon tetrachloride": 1.461, "glycerol": 1.4729,
    "benzene": 1.501, "silicone oil": 1.52045, "bromine": 1.661, "water ice": 1.31, "fused quartz": 1.458,
    "pyrex": 1.470, "acrylic glass": 1.49, "polypropylene": 1.49, "bk7": 1.5046, "sodium chloride": 1.544,
    "amber": 1.55, "pet": 1.5750, "diamond": 2.419,
}

def _ior(props: Props, name, default):
    v = props.get(name, "float", None) if not isinstance(props.p.props.get(name, (None,))[0], str) else None
    if v is not None:
        return float(v)
    if name in props.p.props:
        text = props.get(name, "str").lower()
        if text not in NAMED_IOR:
            raise SceneFileError(f"{props.p.props[name][1]}: unknown {name} {text!r}; give a number or one of "
                                 f"{', '.join(sorted(NAMED_IOR))}")
        return NAMED_IOR[text]
    return default


def _alpha(p: Plugin, props: Props) -> float:
    """A rough BSDF's GGX alpha: Mitsuba's ``alpha`` (default 0.1), isotropic, GGX or Beckmann's alpha."""
    for name in ("alpha_u", "alpha_v"):
        if name in p.props:
            raise SceneFileError(f"{p.props[name][1]}: jaxrt's microfacets are isotropic; give one "
                                 "alpha instead of alpha_u and alpha_v")
    distribution = props.get("distribution", "str", "beckmann")
    if distribution not in ("ggx", "beckmann"):
        raise SceneFileError(f"{p.props['distribution'][1]}: unknown distribution {distribution!r}; use ggx")
    if distribution == "beckmann":
        # Mitsuba's default. The two agree closely at the same alpha for small roughness; jaxrt
        # samples GGX only, so say so rather than refuse every file that leaves the default.
        where = p.props["distribution"][1] if "distribution" in p.props else p.where
        warnings.warn(f"{where}: {p.type} with the Beckmann distribution (Mitsuba's default); jaxrt "
                      "renders GGX of the same alpha. Write <string name=\"distribution\" value=\"ggx\"/> "
                      "to match Mitsuba exactly", stacklevel=4)
    alpha = float(props.get("alpha", "float", 0.1))
    if not 0.0 <= alpha <= 1.0:
        raise SceneFileError(f"{p.props['alpha'][1]}: alpha {alpha} of {p.type}; give a roughness in [0, 1]")
    return alpha


def _conductor(p: Plugin, props: Props) -> dict:
    """``conductor`` / ``roughconductor``: a named metal (``material``) or ``eta`` and ``k``.

    A smooth conductor with ``material="none"`` (Mitsuba's default: reflectance 1
    at every angle) and no ``eta``/``k`` is jaxrt's ``mirror`` (coloured by
    ``specular_reflectance``), which every integrator shades; any other is the
    physical ``conductor`` / ``rough_conductor`` (path and photon integrators).
    """
    from ..materials.metals import METALS

    material = props.get("material", "str", None)
    eta, k = props.get("eta", "rgb", None), props.get("k", "rgb", None)
    if material is not None and (eta is not None or k is not None):
        raise SceneFileError(f"{p.props['material'][1]}: {p.type} has both material and eta/k; give one")
    if (eta is None) != (k is None):
        raise SceneFileError(f"{p.label()}: give both eta and k (or a material name)")
    specular = props.get("specular_reflectance", "rgb", np.ones(3))
    rough = p.type == "roughconductor"
    if eta is None:
        name = material or "none"
        if name not in METALS:
            raise SceneFileError(f"{p.props['material'][1]}: unknown conductor material {name!r}; jaxrt has "
                                 f"{', '.join(sorted(METALS))} (or give eta and k as rgb)")
        if name == "none" and not rough:
            return dict(kind="mirror", albedo=specular.tolist())
        eta, k = np.asarray(METALS[name]["eta"]), np.asarray(METALS[name]["k"])
    row = dict(kind="rough_conductor" if rough else "conductor", eta=np.asarray(eta, float).tolist(),
               k=np.asarray(k, float).tolist(), specular=specular.tolist())
    if rough:
        row["alpha"] = _alpha(p, props)
    return row


class _Builder:
    """Collects what the plugins become: material rows, meshes, spheres, lights, camera, settings."""

    def __init__(self, plugins: list[Plugin], extras: dict, source: str):
        self.source = source
        self.extras = extras
        self.ids = {}
        self._index(plugins)
        self.rows: list[dict] = []
        self.row_of: dict[int, int] = {}  # id(bsdf plugin) -> row
        self.default_row = None
        self.meshes = []
        self.wheres = []
        self.spheres = []
        self.point = None
        self.area = None  # (where, corner, edge_u, edge_v, power)
        self.void = None
        self.sensor = None
        self.integrator = None
        for p in plugins:  # top-level BSDFs take their rows in the order declared
            if p.category == "bsdf":
                self._row(p)
        for p in plugins:
            if p.category == "shape":
                self._shape(p)
            elif p.category == "emitter":
                self._emitter(p)
            elif p.category == "sensor":
                if self.sensor is not None:
                    raise SceneFileError(f"{p.where}: a second <sensor>; jaxrt renders one camera "
                                         f"(the first is at {self.sensor.where}); remove one")
                self.sensor = p
            elif p.category == "integrator":
                self.integrator = p
            elif p.category not in ("bsdf", "texture"):
                raise SceneFileError(f"{p.label()} cannot stand in <scene>; put it inside a shape or sensor")
            elif p.category == "texture":
                raise SceneFileError(f"{p.label()}: jaxrt reads no textures from scene files yet; "
                                     "give the colour as <rgb>")

    def _index(self, plugins):
        for p in plugins:
            if isinstance(p, Plugin):
                if p.id is not None:
                    if p.id in self.ids:
                        raise SceneFileError(f"{p.where}: id {p.id!r} is declared twice (first at "
                                             f"{self.ids[p.id].where}); give each object its own id")
                    self.ids[p.id] = p
                self._index(p.objects)

    def _resolve(self, obj):
        if isinstance(obj, tuple) and obj[0] == "ref":
            _, ref, _, where = obj
            if ref not in self.ids:
                raise SceneFileError(f"{where}: <ref id=\"{ref}\"> names no object; declare one with "
                                     f"id=\"{ref}\" (ids: {', '.join(self.ids) or 'none'})")
            return self.ids[ref]
        return obj

    def _objects(self, p: Plugin, category: str) -> list[Plugin]:
        out = []
        for o in p.objects:
            o = self._resolve(o)
            if o.category == category:
                out.append(o)
            elif o.category not in ("bsdf", "emitter", "film", "sampler", "rfilter", "texture"):
                raise SceneFileError(f"{o.label()} cannot stand inside {p.label().split(': ', 1)[1]}")
        return out

    def _check_children(self, p: Plugin, allowed: tuple):
        for o in p.objects:
            o = self._resolve(o)
            if o.category == "texture":
                raise SceneFileError(f"{o.label()}: jaxrt reads no textures from scene files yet; "
                                     "give the colour as <rgb>")
            if o.category not in allowed:
                raise SceneFileError(f"{o.label()} cannot stand inside {p.label().split(': ', 1)[1]}; "
                                     f"jaxrt reads {', '.join(allowed) or 'nothing'} there")

    # Materials -------------------------------------------------------------

    def _row(self, p: Plugin) -> int:
        if id(p) not in self.row_of:
            row = self._material(p)
            extra = self.extras.get(f"{EXTRA}bsdf_{p.id}") if p.id else None
            if extra is not None:
                try:
                    row = json.loads(extra)
                except ValueError:
                    raise SceneFileError(f"{p.where}: the parameter {EXTRA}bsdf_{p.id} is not JSON; "
                                         "re-export the file") from None
            self.row_of[id(p)] = len(self.rows)
            self.rows.append(row)
        return self.row_of[id(p)]

    def _material(self, p: Plugin) -> dict:
        from .. import materials

        props = Props(p)
        self._check_children(p, ("bsdf",))
        inner = [self._resolve(o) for o in p.objects]
        if p.type == "diffuse":
            row = dict(kind="diffuse", albedo=props.get("reflectance", "rgb", np.full(3, 0.5)).tolist())
        elif p.type in ("conductor", "roughconductor"):
            row = _conductor(p, props)
        elif p.type == "dielectric":
            int_ior, ext_ior = _ior(props, "int_ior", NAMED_IOR["bk7"]), _ior(props, "ext_ior", NAMED_IOR["air"])
            row = dict(kind="glass_fresnel", albedo=[1.0, 1.0, 1.0], ior=int_ior / ext_ior)
        elif p.type == "roughdielectric":
            int_ior, ext_ior = _ior(props, "int_ior", NAMED_IOR["bk7"]), _ior(props, "ext_ior", NAMED_IOR["air"])
            row = dict(kind="rough_dielectric", ior=int_ior / ext_ior, alpha=_alpha(p, props))
        elif p.type == "plastic":
            if props.get("nonlinear", "bool", False):
                raise SceneFileError(f"{p.props['nonlinear'][1]}: jaxrt's plastic is Mitsuba's linear one; "
                                     "remove nonlinear or set it to false")
            int_ior = _ior(props, "int_ior", NAMED_IOR["polypropylene"])
            ext_ior = _ior(props, "ext_ior", NAMED_IOR["air"])
            row = dict(kind="plastic", albedo=props.get("diffuse_reflectance", "rgb", np.full(3, 0.5)).tolist(),
                       ior=int_ior / ext_ior)
        elif p.type == "twosided":  # jaxrt's surfaces are two-sided already
            if len(inner) != 1:
                raise SceneFileError(f"{p.label()} with {len(inner)} BSDFs; jaxrt shades both sides alike: "
                                     "give one BSDF")
            props.done()
            return self._material(inner[0])
        elif p.type == "blendbsdf":
            weight = float(props.get("weight", "float", required=True))
            kinds = [self._material(o) for o in inner]
            pair = [k["kind"] for k in kinds]
            if sorted(pair) != ["diffuse", "mirror"] or not np.allclose(kinds[pair.index("mirror")]["albedo"], 1.0):
                raise SceneFileError(f"{p.label()}: jaxrt blends a diffuse BSDF with a white conductor "
                                     f"(semi_specular), not {' and '.join(pair)}; use those two")
            r = 1.0 - weight if pair[0] == "diffuse" else weight  # weight is the second BSDF's share
            row = dict(kind="semi_specular", albedo=kinds[pair.index("diffuse")]["albedo"], reflectance=r)
        elif p.type in materials.REGISTRY:  # a jaxrt kind of the same name: its parameters by name
            kind = materials.get(p.type)
            row = dict(kind=p.type)
            for prm in kind.params:
                v = props.get(prm.name, "rgb" if prm.size == 3 else "float", None)
                if v is not None:
                    row[prm.name] = np.asarray(v).tolist()
        else:
            supported = ", ".join(SUPPORTED["bsdf"] + tuple(k for k in materials.KINDS if k not in SUPPORTED["bsdf"]))
            raise SceneFileError(f"{p.label()}: jaxrt has no BSDF {p.type!r}; use one of {supported}")
        props.done()
        return row

    def _shape_row(self, p: Plugin) -> int:
        bsdfs = self._objects(p, "bsdf")
        if len(bsdfs) > 1:
            raise SceneFileError(f"{p.label()} has {len(bsdfs)} BSDFs; give one")
        if bsdfs:
            return self._row(bsdfs[0])
        if self.default_row is None:  # Mitsuba's default: diffuse, reflectance 0.5
            self.default_row = len(self.rows)
            self.rows.append(dict(kind="diffuse", albedo=[0.5, 0.5, 0.5]))
        return self.default_row

    # Shapes ------------------------------------------------------------------

    def _shape(self, p: Plugin):
        from ..meshes import Mesh, MeshError, load_mesh

        props = Props(p)
        self._check_children(p, ("bsdf", "emitter"))
        emitters = self._objects(p, "emitter")
        row = self._shape_row(p)
        m = props.get("to_world", "transform", None)
        props.get("flip_normals", "bool", False)  # both sides are shaded alike
        if p.type == "sphere":
            centre = props.get("center", "point", np.zeros(3))
            radius = float(props.get("radius", "float", 1.0))
            if m is not None:
                lin = m[:3, :3]
                s = np.linalg.svd(lin, compute_uv=False)
                if not np.allclose(s, s[0], rtol=1e-6):
                    raise SceneFileError(f"{p.label()}: to_world scales unevenly {s.round(6).tolist()}; jaxrt's "
                                         "spheres stay round: use one scale, or a mesh")
                centre, radius = lin @ centre + m[:3, 3], radius * float(s[0])
            if emitters:
                raise SceneFileError(f"{p.label()}: jaxrt lights rectangles, not spheres; use a point emitter "
                                     "or a rectangle with an area emitter")
            props.done()
            self.spheres.append((centre, radius, row))
            return
        if p.type in ("obj", "ply"):
            name = props.get("filename", "str", required=True)
            path = os.path.join(p.props["__folder__"][0], name)
            try:
                mesh = load_mesh(path)
            except MeshError as e:
                raise SceneFileError(f"{p.props['filename'][1]}: {e}") from None
            if props.get("face_normals", "bool", False):
                mesh = Mesh(mesh.vertices, mesh.faces, None, mesh.uvs, mesh.face_colour, mesh.name)
            elif mesh.normals is None:  # as Mitsuba does: smooth, from the faces
                mesh = Mesh(mesh.vertices, mesh.faces, vertex_normals(mesh.vertices, mesh.faces), mesh.uvs,
                            mesh.face_colour, mesh.name)
        elif p.type == "rectangle":
            mesh = Mesh(np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float64),
                        np.array([[0, 1, 2], [2, 3, 0]]), name=p.where)
        elif p.type == "cube":
            c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
            faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                              [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
            mesh = Mesh(c, faces, name=p.where)
        elif p.type == "disk":
            a = np.linspace(0, 2 * np.pi, DISK_SEGMENTS, endpoint=False)
            v = np.concatenate([np.zeros((1, 3)), np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1)])
            i = np.arange(DISK_SEGMENTS)
            mesh = Mesh(v, np.stack([np.zeros_like(i), 1 + i, 1 + (i + 1) % DISK_SEGMENTS], 1), name=p.where)
        else:
            raise SceneFileError(f"{p.label()}: jaxrt has no shape {p.type!r}; use one of "
                                 f"{', '.join(SUPPORTED['shape'])}")
        props.done()
        # Mitsuba's face normal is cross(v1 - v0, v2 - v0), jaxrt's cross(v2 - v0, v1 - v0):
        # (v0, v2, v1) keeps the side a normal (and a one-sided area emitter) faces.
        mesh = Mesh(mesh.vertices, np.ascontiguousarray(mesh.faces[:, [0, 2, 1]]), mesh.normals, mesh.uvs,
                    mesh.face_colour, mesh.name)
        if m is not None:
            try:
                mesh = mesh.transformed(m)
            except MeshError as e:
                raise SceneFileError(f"{p.props['to_world'][1]}: {e}") from None
        if emitters:
            if len(emitters) > 1 or emitters[0].type != "area":
                raise SceneFileError(f"{emitters[0].label()}: a shape carries one area emitter")
            row = self._area(p, emitters[0], mesh, row)
        self.meshes.append((mesh, row))
        self.wheres.append(p.label())

    # Emitters ------------------------------------------------------------------

    def _area(self, shape: Plugin, e: Plugin, mesh, row: int) -> int:
        props = Props(e)
        radiance = props.get("radiance", "rgb", np.ones(3))
        props.done(IGNORED["emitter"])
        if self.area is not None:
            raise SceneFileError(f"{e.label()}: a second area emitter; jaxrt has one area light (the first is at "
                                 f"{self.area[0]}); merge them or use a point emitter")
        corners = mesh.vertices[mesh.faces]
        quad = _parallelogram(mesh)
        if quad is None:
            raise SceneFileError(f"{e.label()}: jaxrt's area light is a rectangle (a grid of point lights); "
                                 f"this {shape.type} has {len(corners)} triangles: use type=\"rectangle\"")
        corner, eu, ev = quad
        area = float(np.linalg.norm(np.cross(eu, ev)))
        # A Lambertian emitter of radiance L has intensity L A straight ahead; the grid of
        # isotropic point lights of total power P has P / 4 pi: equal there.
        self.area = (e.where, corner, eu, ev, 4 * np.pi * area * radiance)
        if self.rows[row].get("kind") == "emitter":  # the file's own row (jaxrt_bsdf_...)
            return row
        # The surface emits the file's radiance: what the path and photon integrators see.
        self.rows.append(dict(kind="emitter", albedo=[1.0, 1.0, 1.0], radiance=radiance.tolist()))
        return len(self.rows) - 1

    def _emitter(self, p: Plugin):
        props = Props(p)
        if p.type == "point":
            m = props.get("to_world", "transform", None)
            position = props.get("position", "point", None)
            if position is None:
                position = np.zeros(3) if m is None else m[:3, 3]
            intensity = props.get("intensity", "rgb", np.ones(3))
            props.done(IGNORED["emitter"])
            if self.point is not None:
                raise SceneFileError(f"{p.where}: a second point emitter; jaxrt has one point light (the first is at "
                                     f"{self.point[0]}); remove one or use an area light")
            self.point = (p.where, np.asarray(position, np.float64), 4 * np.pi * intensity)
        elif p.type == "constant":
            self.void = props.get("radiance", "rgb", np.ones(3))
            props.done(IGNORED["emitter"])
        elif p.type == "area":
            raise SceneFileError(f"{p.label()}: an area emitter belongs inside a <shape type=\"rectangle\">")
        else:
            raise SceneFileError(f"{p.label()}: jaxrt has no emitter {p.type!r}; use point, area (in a "
                                 "rectangle) or constant")

    # Camera and settings -------------------------------------------------------

    def camera(self, width=None, height=None):
        """The :class:`jaxrt.Camera` of the sensor (jaxrt's default camera without one)."""
        import jax.numpy as jnp

        from .. import camera as cam

        if self.sensor is None:
            return cam.make_camera(width or 500, height or 500)
        p = self.sensor
        props = Props(p)
        self._check_children(p, ("film", "sampler"))
        films = self._objects(p, "film")
        w, h = FILM_DEFAULT
        self.spp = 1
        for f in films:
            fp = Props(f)
            if f.type != "hdrfilm":
                raise SceneFileError(f"{f.label()}: use <film type=\"hdrfilm\">")
            w, h = fp.get("width", "int", w), fp.get("height", "int", h)
            for r in f.objects:
                r = self._resolve(r)
                if r.category != "rfilter" or r.type not in SUPPORTED["rfilter"]:
                    raise SceneFileError(f"{r.label()}: jaxrt reads rfilter box, tent or gaussian here (and "
                                         "averages each pixel's samples with equal weights)")
                Props(r).done(IGNORED["rfilter"])
            fp.done(IGNORED["film"])
        for s in self._objects(p, "sampler"):
            sp = Props(s)
            if s.type not in SUPPORTED["sampler"]:
                raise SceneFileError(f"{s.label()}: jaxrt has no sampler {s.type!r}; use independent")
            self.spp = sp.get("sample_count", "int", 4)
            sp.done(IGNORED["sampler"])
        w0, h0 = w, h
        if width is not None or height is not None:
            w, h = width or w, height or h
        cam.check_size(w, h)
        fov = props.get("fov", "float", None)
        if fov is None:
            raise SceneFileError(f"{p.label()} needs <float name=\"fov\" value=\"degrees\"/> "
                                 "(jaxrt does not read focal_length)")
        if not 0 < fov < 180:
            raise SceneFileError(f"{p.props['fov'][1]}: fov {fov} is not an angle in (0, 180) degrees")
        axis = props.get("fov_axis", "str", "x")
        if axis not in ("x", "y", "smaller", "larger"):
            raise SceneFileError(f"{p.props['fov_axis'][1]}: fov_axis {axis!r}; use x, y, smaller or larger")
        if axis == "smaller":
            axis = "x" if w0 <= h0 else "y"
        elif axis == "larger":
            axis = "x" if w0 >= h0 else "y"
        tan = math.tan(math.radians(fov) / 2)
        focal = (w0 / 2 / tan if axis == "x" else h0 / 2 / tan) * (w / w0)  # keep the field of view at another size
        m = props.get("to_world", "transform", np.eye(4))
        props.done(IGNORED["sensor"])
        cols = m[:3, :3].astype(np.float64)
        norms = np.linalg.norm(cols, axis=0)
        if np.any(norms < 1e-12):
            raise SceneFileError(f"{p.props['to_world'][1]}: the sensor's to_world is singular")
        if not np.allclose(norms, 1.0, rtol=0, atol=1e-6):
            cols = cols / norms
        # Mitsuba's camera space: +x left, +y up, +z forward; jaxrt's: right, down, forward.
        rotation = np.stack([-cols[:, 0], -cols[:, 1], cols[:, 2]], axis=1)
        f32 = lambda v: jnp.asarray(np.asarray(v, np.float32))  # noqa: E731
        return cam.Camera(f32(m[:3, 3]), f32(rotation), f32(focal), w, h)

    def settings(self):
        """The :class:`jaxrt.Settings`: the integrator's, radiometric model, or the file's ``jaxrt_settings``."""
        from .. import integrators
        from ..settings import Settings

        text = self.extras.get(f"{EXTRA}settings")
        if text is not None:
            try:
                return Settings(**json.loads(text))
            except ValueError as e:
                raise SceneFileError(f"{self.source}: parameter {EXTRA}settings: {e}") from None
        changes = dict(model="physical", shadows=True, shading="direct")
        spp = getattr(self, "spp", 1)
        if spp > 1:
            changes["aa"] = f"jittered:{spp}:all"
        p = self.integrator
        if p is not None:
            props = Props(p)
            if p.type == "direct":
                changes["integrator"] = "direct"
            elif p.type == "path":
                depth = props.get("max_depth", "int", -1)
                changes["max_bounces"] = 10 if depth < 0 else max(depth - 1, 0)
                if "path" in integrators.REGISTRY:
                    changes["integrator"] = "path"
                    changes["max_depth"] = depth
                    changes["rr_depth"] = props.get("rr_depth", "int", 5)
                else:
                    warnings.warn(f"{p.where}: jaxrt has no path tracer here; rendering with 'auto' (direct "
                                  "light, plus mirror and glass bounces)", stacklevel=3)
            else:
                raise SceneFileError(f"{p.label()}: jaxrt has no integrator {p.type!r}; use direct or path "
                                     f"(jaxrt's own: {', '.join(integrators.REGISTRY)})")
            props.done(IGNORED["integrator"])
        return Settings(**changes)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(V, 3)`` unit vertex normals weighted by each face's angle at the vertex (Thürmer and
    Wüthrich 1998, what Mitsuba 3 computes for a mesh file without normals), along
    ``cross(v1 - v0, v2 - v0)`` of the file's winding; 0 for a vertex no face uses."""
    v = np.asarray(vertices, np.float64)[faces]  # (F, 3, 3)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    out = np.zeros((len(vertices), 3))
    for k in range(3):
        a, b = v[:, (k + 1) % 3] - v[:, k], v[:, (k + 2) % 3] - v[:, k]
        cos = np.sum(a * b, 1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        np.add.at(out, faces[:, k], np.arccos(np.clip(cos, -1, 1))[:, None] * n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(length > 0, out / np.maximum(length, 1e-300), 0.0)


def _parallelogram(mesh):
    """``(corner, edge_u, edge_v)`` when the mesh is two triangles making a parallelogram, else ``None``."""
    pts = np.unique(mesh.vertices[mesh.faces].reshape(-1, 3), axis=0)
    if len(mesh.faces) != 2 or len(pts) != 4:
        return None
    for i in range(4):
        others = [j for j in range(4) if j != i]
        for a in range(3):
            b, c = [others[k] for k in range(3) if k != a]
            eu, ev = pts[b] - pts[i], pts[c] - pts[i]
            if np.allclose(pts[i] + eu + ev, pts[others[a]], atol=1e-6 * (1 + np.abs(pts).max())):
                return pts[i], eu, ev
    return None


# --------------------------------------------------------------------------
# 3. The scene
# --------------------------------------------------------------------------


def film_size(path) -> tuple[int, int]:
    """``(width, height)`` of the scene file's film (Mitsuba's default 768 x 576 without one)."""
    plugins, _ = parse_file(path, {})
    w, h = FILM_DEFAULT
    for p in plugins:
        if p.category == "sensor":
            for f in p.objects:
                if isinstance(f, Plugin) and f.category == "film":
                    w = f.props.get("width", (w,))[0]
                    h = f.props.get("height", (h,))[0]
    return w, h


def load_scene(source, *, width: int | None = None, height: int | None = None, **params):
    """Read a Mitsuba 3 scene (an XML file's path, or a ``load_dict``-style dict) into a :class:`jaxrt.Preset`.

    Args:
      source: path of a ``.xml`` file, or a dict as Mitsuba's ``load_dict`` takes
        (``{"type": "scene", "shape": {"type": "ply", ...}, ...}``; relative
        file names are relative to the working directory).
      width, height: the image size, overriding the film's (the field of view
        is kept).
      params: values for the file's ``$name`` parameters (as Mitsuba's
        ``load_file(path, name=value)``), overriding its ``<default>``.

    Returns:
      A :class:`jaxrt.Preset` named after the file, whose settings render it
      radiometrically (``model="physical"``, no ambient term) unless the file
      carries jaxrt's own (``jaxrt_settings``, written by :func:`export_scene`).

    Raises:
      SceneFileError: naming the file and line (or the dict key) and the fix,
        for anything outside the supported subset (``docs/scene-files.md``),
        a missing or malformed mesh, an undefined ``$name`` or ``<ref>``, an
        include cycle; :class:`jaxrt.SceneError` for bad numbers.
    """
    from ..scene import make_scene
    from ..scenes import Preset

    if isinstance(source, dict):
        if source.get("type") != "scene":
            raise SceneFileError("dict: the top level must be {'type': 'scene', ...}")
        folder = os.getcwd()
        plugins = [from_dict(v, f"dict[{k!r}]", folder) for k, v in source.items() if k != "type"]
        extras, name = {k: str(v) for k, v in params.items()}, "dict"
    else:
        path = os.fspath(source)
        plugins, extras = parse_file(path, params)
        name = os.path.splitext(os.path.basename(path))[0]
    b = _Builder(plugins, extras, name)
    camera = b.camera(width, height)
    settings = b.settings()
    if not b.rows:
        b.rows.append(dict(kind="diffuse", albedo=[0.5, 0.5, 0.5]))
    light_position, light_power = (np.zeros(3), np.zeros(3)) if b.point is None else b.point[1:]
    ambient = _extra_vec(extras, "ambient", np.zeros(3))
    void = b.void if b.void is not None else np.zeros(3)
    sph = b.spheres
    try:
        scene = make_scene(
            meshes=b.meshes, materials=b.rows, light_position=light_position, light_power=light_power,
            spheres_center=[s[0] for s in sph] if sph else None, spheres_radius=[s[1] for s in sph] if sph else None,
            spheres_material=np.asarray([s[2] for s in sph]) if sph else None, ambient=ambient, void=void,
        )
    except SceneError as e:  # name the shape the numbers came from
        m = re.match(r"meshes\[(\d+)\]", str(e))
        if m is None:
            raise SceneFileError(f"{name}: {e}") from None
        raise SceneFileError(f"{b.wheres[int(m.group(1))]}: {e}") from None
    if b.area is not None:
        scene = _with_area_light(scene, b.area, extras)
    description = f"scene file {source if not isinstance(source, dict) else 'dict'}"
    return Preset(name, description, scene, camera, settings)


def _extra_vec(extras, key, default):
    text = extras.get(EXTRA + key)
    if text is None:
        return default
    return numbers(text, f"parameter {EXTRA}{key}", key, (1, 3))


def _with_area_light(scene, area, extras):
    import jax.numpy as jnp

    from ..lights import AreaLight
    from ..scene import PointLight

    _, corner, eu, ev, power = area
    nx, ny, jittered = DEFAULT_GRID
    text = extras.get(f"{EXTRA}area_light")
    if text is not None:
        d = json.loads(text)
        corner, eu, ev, power = d["corner"], d["edge_u"], d["edge_v"], d["power"]
        nx, ny, jittered = d["nx"], d["ny"], d["jittered"]
    f32 = lambda v: jnp.asarray(np.asarray(v, np.float32))  # noqa: E731
    light = AreaLight(f32(corner), f32(eu), f32(ev), f32(power), nx, ny, bool(jittered))
    return scene.replace(area_light=light, light=PointLight(light.centre, light.power))
