"""Mitsuba 3 scene files, step 1: the XML (or ``load_dict``-style dict) as a tree of :class:`Plugin` objects.

What this module owns: reading the XML through expat (every element keeps its
file and line), ``<include>`` (relative to the including file; a cycle is
refused), ``<default>`` and ``$name`` parameters, property values and
transforms, the dict form, and :class:`Props`, the typed reader that refuses
a property nobody read. The tables of the supported subset (``SUPPORTED``,
``READS``, ``IGNORED``) live here because the errors quote them.
:mod:`jaxrt.loaders.mitsuba` interprets the tree.
"""

from __future__ import annotations

import math
import os
import re
import xml.parsers.expat
from dataclasses import dataclass, field

import numpy as np

from ..scene import SceneError

#: The plugins jaxrt reads, by category (the XML tag), and what each becomes.
SUPPORTED = {
    "shape": ("obj", "ply", "rectangle", "cube", "sphere", "disk"),
    "bsdf": ("diffuse", "conductor", "roughconductor", "dielectric", "roughdielectric", "plastic", "twosided",
             "blendbsdf"),
    "emitter": ("point", "area", "constant"),
    "sensor": ("perspective",),
    "film": ("hdrfilm",),
    "sampler": ("independent", "stratified", "multijitter", "ldsampler", "orthogonal"),
    "rfilter": ("box", "tent", "gaussian"),
    "integrator": ("direct", "path"),
}
PROPERTY_TAGS = ("float", "integer", "boolean", "string", "rgb", "spectrum", "point", "vector", "transform")


class SceneFileError(SceneError):
    """A scene file jaxrt cannot read; the message names the file and line (or dict key) and the fix."""


@dataclass
class Node:
    """One XML element: ``tag``, ``attrs``, ``children`` and where it is (``file:line``)."""

    tag: str
    attrs: dict
    children: list
    where: str


@dataclass
class Plugin:
    """One Mitsuba object: category (tag), type, id, its properties ``name -> (value, where)``
    and nested objects (``name`` set when given), with where it was declared."""

    category: str
    type: str
    id: str | None
    name: str | None
    props: dict = field(default_factory=dict)
    objects: list = field(default_factory=list)
    where: str = ""
    used: set = field(default_factory=set)

    def label(self) -> str:
        """``<shape type="ply">`` at file:line, for messages."""
        return f'{self.where}: <{self.category} type="{self.type}">'


# --------------------------------------------------------------------------
# 1. Parsing
# --------------------------------------------------------------------------


def _read_xml(path: str) -> Node:
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise SceneFileError(f"{path}: no such scene file; check the path") from None
    except OSError as e:
        raise SceneFileError(f"{path}: cannot read the scene file ({e.strerror}); check its permissions") from None
    parser = xml.parsers.expat.ParserCreate()
    root = Node("#document", {}, [], f"{path}:1")
    stack = [root]

    def start(tag, attrs):
        node = Node(tag, dict(attrs), [], f"{path}:{parser.CurrentLineNumber}")
        stack[-1].children.append(node)
        stack.append(node)

    parser.StartElementHandler = start
    parser.EndElementHandler = lambda tag: stack.pop()
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as e:
        raise SceneFileError(f"{path}:{e.lineno}: not well-formed XML ({xml.parsers.expat.ErrorString(e.code)}); "
                             "fix the markup") from None
    if len(root.children) != 1 or root.children[0].tag != "scene":
        raise SceneFileError(f"{path}:1: the root element must be <scene version=\"3.0.0\">; "
                             "wrap the file in <scene>...</scene>")
    return root.children[0]


def _expand_includes(node: Node, path: str, chain: tuple) -> Node:
    out = []
    for child in node.children:
        if child.tag == "include":
            name = child.attrs.get("filename")
            if not name:
                raise SceneFileError(f"{child.where}: <include> needs filename=\"...\"; name the file to include")
            target = os.path.normpath(os.path.join(os.path.dirname(path), name))
            real = os.path.realpath(target)
            if real in chain:
                raise SceneFileError(f"{child.where}: <include filename=\"{name}\"> includes itself "
                                     f"(through {' -> '.join(os.path.basename(c) for c in chain)}); remove the cycle")
            included = _expand_includes(_read_xml(target), target, chain + (real,))
            out.extend(included.children)
        else:
            out.append(_expand_includes(child, path, chain))
    return Node(node.tag, node.attrs, out, node.where)


_PARAM = re.compile(r"\$(\w+)")


def _substitute(node: Node, params: dict) -> Node:
    def sub(text, where):
        def one(m):
            if m.group(1) not in params:
                raise SceneFileError(f"{where}: ${m.group(1)} is not defined; add <default name=\"{m.group(1)}\" "
                                     f"value=\"...\"/> or pass {m.group(1)}=... to load_scene")
            return str(params[m.group(1)])

        return _PARAM.sub(one, text)

    attrs = {k: sub(v, node.where) for k, v in node.attrs.items()}
    return Node(node.tag, attrs, [_substitute(c, params) for c in node.children], node.where)


def parse_file(path: str, params: dict) -> tuple[list[Plugin], dict]:
    """``(top-level plugins, parameters)`` of the XML file ``path``."""
    path = os.fspath(path)
    root = _expand_includes(_read_xml(path), path, (os.path.realpath(path),))
    values = {}
    for child in root.children:
        if child.tag == "default":
            name, value = child.attrs.get("name"), child.attrs.get("value")
            if name is None or value is None:
                raise SceneFileError(f"{child.where}: <default> needs name=\"...\" and value=\"...\"")
            values.setdefault(name, value)
    values.update({k: str(v) for k, v in params.items()})
    root = _substitute(root, values)
    plugins = [_plugin(c, os.path.dirname(path)) for c in root.children if c.tag != "default"]
    return plugins, values


def numbers(text: str, where: str, what: str, count=None) -> np.ndarray:
    try:
        arr = np.asarray([float(x) for x in text.replace(",", " ").split()], np.float64)
    except ValueError:
        raise SceneFileError(f"{where}: {what} {text!r} is not numbers; write e.g. value=\"0.5, 0.5, 0.5\"") from None
    if count is not None and len(arr) not in count:
        raise SceneFileError(f"{where}: {what} {text!r} has {len(arr)} numbers; give {' or '.join(map(str, count))}")
    return arr


def _point(node: Node, what: str) -> np.ndarray:
    if "value" in node.attrs:
        v = numbers(node.attrs["value"], node.where, what, (1, 3))
        return np.repeat(v, 3) if len(v) == 1 else v
    try:
        return np.asarray([float(node.attrs.get(k, 0.0)) for k in "xyz"])
    except ValueError:
        raise SceneFileError(f"{node.where}: <{node.tag}> x, y, z must be numbers") from None


def _rotation(axis, degrees) -> np.ndarray:
    axis = np.asarray(axis, np.float64)
    axis = axis / np.linalg.norm(axis)
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    x, y, z = axis
    r = np.array([[c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
                  [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
                  [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)]])
    m = np.eye(4)
    m[:3, :3] = r
    return m


def look_at_matrix(origin, target, up) -> np.ndarray:
    """Mitsuba's ``lookat``: columns ``left, up', forward, origin`` (camera +x is left, +y up)."""
    origin, target, up = (np.asarray(v, np.float64) for v in (origin, target, up))
    d = target - origin
    d = d / np.linalg.norm(d)
    left = np.cross(up, d)
    if np.linalg.norm(left) < 1e-12:
        raise ValueError("up is parallel to the viewing direction")
    left = left / np.linalg.norm(left)
    new_up = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, d, origin
    return m


def _transform(node: Node) -> np.ndarray:
    m = np.eye(4)
    for op in node.children:
        t = np.eye(4)
        if op.tag == "translate":
            t[:3, 3] = _point(op, "translate")
        elif op.tag == "scale":
            if "value" in op.attrs:
                t[:3, :3] = np.diag(_point(op, "scale"))
            else:  # Mitsuba: an axis not given scales by 1
                try:
                    t[:3, :3] = np.diag([float(op.attrs.get(k, 1.0)) for k in "xyz"])
                except ValueError:
                    raise SceneFileError(f"{op.where}: <scale> x, y, z must be numbers") from None
        elif op.tag == "rotate":
            if "angle" not in op.attrs:
                raise SceneFileError(f"{op.where}: <rotate> needs angle=\"degrees\" and an axis x/y/z or value")
            axis = _point(op, "rotate axis")
            if not np.any(axis):
                raise SceneFileError(f"{op.where}: <rotate> has no axis; give x=\"1\", y=\"1\", z=\"1\" or value")
            t = _rotation(axis, float(op.attrs["angle"]))
        elif op.tag == "matrix":
            v = numbers(op.attrs.get("value", ""), op.where, "matrix", (9, 16))
            if len(v) == 9:
                t[:3, :3] = v.reshape(3, 3)
            else:
                t = v.reshape(4, 4)
        elif op.tag == "lookat":
            try:
                origin, target = (numbers(op.attrs[k], op.where, k, (3,)) for k in ("origin", "target"))
            except KeyError as e:
                raise SceneFileError(f"{op.where}: <lookat> needs {e.args[0]}=\"x, y, z\"") from None
            up = numbers(op.attrs.get("up", "0, 1, 0"), op.where, "up", (3,))
            try:
                t = look_at_matrix(origin, target, up)
            except ValueError as e:
                raise SceneFileError(f"{op.where}: <lookat>: {e}; give another up") from None
        else:
            raise SceneFileError(f"{op.where}: <{op.tag}> is not a transform; use translate, scale, rotate, "
                                 "matrix or lookat")
        m = t @ m  # Mitsuba applies the operations in the order written
    return m


def _plugin(node: Node, folder: str) -> Plugin:
    if node.tag not in SUPPORTED and node.tag not in ("texture",):
        known = ", ".join(list(SUPPORTED) + ["include", "default", "ref"])
        if node.tag in PROPERTY_TAGS:
            raise SceneFileError(f"{node.where}: <{node.tag}> directly in <scene>; put it inside a plugin")
        raise SceneFileError(f"{node.where}: unknown element <{node.tag}>; jaxrt reads {known}")
    kind = node.attrs.get("type")
    if kind is None:
        raise SceneFileError(f"{node.where}: <{node.tag}> needs type=\"...\"; one of "
                             f"{', '.join(SUPPORTED.get(node.tag, ()))}")
    p = Plugin(node.tag, kind, node.attrs.get("id"), node.attrs.get("name"), where=node.where)
    p.props["__folder__"] = (folder, node.where)
    for c in node.children:
        name = c.attrs.get("name")
        if c.tag in PROPERTY_TAGS:
            if name is None:
                raise SceneFileError(f"{c.where}: <{c.tag}> needs name=\"...\"")
            p.props[name] = (_value(c), c.where)
        elif c.tag == "ref":
            if "id" not in c.attrs:
                raise SceneFileError(f"{c.where}: <ref> needs id=\"...\" naming an object declared with that id")
            p.objects.append(("ref", c.attrs["id"], name, c.where))
        else:
            child = _plugin(c, folder)
            p.objects.append(child)
    return p


def _value(node: Node):
    v = node.attrs.get("value")
    if node.tag == "transform":
        return _transform(node)
    if node.tag in ("point", "vector"):
        return _point(node, node.tag)
    if v is None:
        raise SceneFileError(f"{node.where}: <{node.tag} name=\"{node.attrs.get('name')}\"> needs value=\"...\"")
    if node.tag == "float":
        return float(numbers(v, node.where, "float", (1,))[0])
    if node.tag == "integer":
        try:
            return int(v)
        except ValueError:
            raise SceneFileError(f"{node.where}: integer {v!r} is not a whole number") from None
    if node.tag == "boolean":
        if v.lower() not in ("true", "false"):
            raise SceneFileError(f"{node.where}: boolean {v!r}; write true or false")
        return v.lower() == "true"
    if node.tag == "string":
        return v
    if node.tag == "rgb":
        arr = numbers(v, node.where, "rgb", (1, 3))
        return np.repeat(arr, 3) if len(arr) == 1 else arr
    if node.tag == "spectrum":
        if ":" in v:
            raise SceneFileError(f"{node.where}: a sampled spectrum ({v[:30]!r}); jaxrt renders in RGB: "
                                 "give <rgb name=\"...\" value=\"r, g, b\"/> instead")
        return np.repeat(numbers(v, node.where, "spectrum", (1,)), 3)
    raise AssertionError(node.tag)


# Dicts (Mitsuba's load_dict) -------------------------------------------------

_CATEGORY_OF = {t: cat for cat, types in SUPPORTED.items() for t in types}


def _dict_value(v, where):
    if hasattr(v, "matrix"):  # a mi.ScalarTransform4f
        return np.asarray(v.matrix, np.float64).reshape(4, 4)
    if isinstance(v, dict) and v.get("type") in ("rgb", "spectrum"):
        value = v.get("value")
        if isinstance(value, (list, tuple)) and len(value) and isinstance(value[0], (list, tuple)):
            raise SceneFileError(f"{where}: a sampled spectrum; jaxrt renders in RGB: give {{'type': 'rgb', ...}}")
        arr = np.atleast_1d(np.asarray(value, np.float64))
        return np.repeat(arr, 3) if arr.shape == (1,) else arr
    if isinstance(v, (list, tuple, np.ndarray)):
        arr = np.asarray(v, np.float64)
        return arr
    return v


def from_dict(d: dict, where: str, folder: str, name=None, category=None) -> Plugin:
    if not isinstance(d, dict) or "type" not in d:
        raise SceneFileError(f"{where}: expected a dict with a 'type'; got {type(d).__name__}")
    kind = d["type"]
    category = category or _CATEGORY_OF.get(kind)
    if category is None:
        supported = "; ".join(f"{c}: {', '.join(t)}" for c, t in SUPPORTED.items())
        raise SceneFileError(f"{where}: unknown plugin type {kind!r}; jaxrt reads {supported}")
    p = Plugin(category, kind, d.get("id"), name, where=where)
    p.props["__folder__"] = (folder, where)
    for key, v in d.items():
        if key in ("type", "id"):
            continue
        at = f"{where}[{key!r}]"
        if isinstance(v, dict) and v.get("type") == "ref":
            p.objects.append(("ref", v.get("id"), key, at))
        elif isinstance(v, dict) and v.get("type") not in ("rgb", "spectrum"):
            p.objects.append(from_dict(v, at, folder, name=key))
        else:
            p.props[key] = (_dict_value(v, at), at)
    return p


# --------------------------------------------------------------------------
# 2. Interpretation
# --------------------------------------------------------------------------


class Props:
    """Typed access to a plugin's properties; :meth:`done` refuses any left unread."""

    def __init__(self, plugin: Plugin):
        self.p = plugin

    def get(self, name, kind, default=None, required=False):
        if name not in self.p.props:
            if required:
                raise SceneFileError(f"{self.p.label()} needs the property {name!r}")
            return default
        self.p.used.add(name)
        value, where = self.p.props[name]
        ok = {
            "float": lambda v: isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool),
            "int": lambda v: isinstance(v, (int, np.integer)) and not isinstance(v, bool),
            "bool": lambda v: isinstance(v, (bool, np.bool_)),
            "str": lambda v: isinstance(v, str),
            "rgb": lambda v: (isinstance(v, np.ndarray) and v.shape == (3,)) or (
                isinstance(v, (int, float)) and not isinstance(v, bool)),
            "point": lambda v: isinstance(v, np.ndarray) and v.shape == (3,),
            "transform": lambda v: isinstance(v, np.ndarray) and v.shape == (4, 4),
        }[kind]
        if not ok(value):
            raise SceneFileError(f"{where}: {name!r} of {self.p.label().split(': ', 1)[1]} is {value!r}; "
                                 f"expected a {kind}")
        if kind == "rgb" and not isinstance(value, np.ndarray):
            value = np.full(3, float(value))
        return value

    def done(self, ignored=()):
        for name in self.p.props:
            if name == "__folder__" or name in self.p.used or name in ignored:
                continue
            where = self.p.props[name][1]
            reads = sorted(n for n in READS.get((self.p.category, self.p.type), ()) if n not in ignored)
            raise SceneFileError(f"{where}: jaxrt does not read property {name!r} of "
                                 f"{self.p.label().split(': ', 1)[1]}; remove it"
                                 + (f" (jaxrt reads {', '.join(reads)})" if reads else ""))


#: The properties jaxrt reads, per plugin (for the message when one is not).
READS = {
    ("shape", "obj"): ("filename", "to_world", "face_normals", "flip_normals"),
    ("shape", "ply"): ("filename", "to_world", "face_normals", "flip_normals"),
    ("shape", "rectangle"): ("to_world", "flip_normals"),
    ("shape", "cube"): ("to_world", "flip_normals"),
    ("shape", "disk"): ("to_world", "flip_normals"),
    ("shape", "sphere"): ("center", "radius", "to_world", "flip_normals"),
    ("bsdf", "diffuse"): ("reflectance",),
    ("bsdf", "conductor"): ("material", "eta", "k", "specular_reflectance"),
    ("bsdf", "roughconductor"): ("material", "eta", "k", "specular_reflectance", "alpha", "distribution"),
    ("bsdf", "dielectric"): ("int_ior", "ext_ior"),
    ("bsdf", "roughdielectric"): ("int_ior", "ext_ior", "alpha", "distribution"),
    ("bsdf", "plastic"): ("diffuse_reflectance", "int_ior", "ext_ior", "nonlinear"),
    ("bsdf", "blendbsdf"): ("weight",),
    ("emitter", "point"): ("position", "intensity", "to_world"),
    ("emitter", "area"): ("radiance",),
    ("emitter", "constant"): ("radiance",),
    ("sensor", "perspective"): ("fov", "fov_axis", "to_world"),
    ("film", "hdrfilm"): ("width", "height"),
    ("integrator", "direct"): (),
    ("integrator", "path"): ("max_depth", "rr_depth"),
}
#: Accepted and without effect in jaxrt (documented in docs/scene-files.md).
IGNORED = {
    "sensor": ("near_clip", "far_clip"),
    "film": ("pixel_format", "component_format", "file_format", "sample_border", "banner"),
    "sampler": ("seed",),
    "rfilter": ("stddev", "radius"),
    "integrator": ("emitter_samples", "bsdf_samples", "shading_samples", "hide_emitters"),
    "emitter": ("scale",),
}
