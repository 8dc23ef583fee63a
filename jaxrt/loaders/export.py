"""Write a jaxrt scene as a Mitsuba 3 XML file, its triangles as binary PLY files beside it.

What Mitsuba can say is written the Mitsuba way (materials as BSDFs, the
point light's power as intensity ``P / 4 pi``, the void colour as a
``constant`` emitter, the camera as a ``perspective`` sensor); what it cannot
(the report's ambient term, jaxrt's settings, a material row the BSDF does
not give back exactly, the area light's grid) goes into ``<default
name="jaxrt_...">`` parameters, which Mitsuba accepts and ignores and
:func:`jaxrt.loaders.load_scene` reads. Triangles are written in their order,
one PLY per run of triangles sharing a material, so loading the file gives
back the same triangles, materials, spheres, lights and camera.
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET

import numpy as np

from .mitsuba import EXTRA


def _num(x) -> str:
    """The shortest text that reads back as the same float32 (jaxrt's numbers are float32)."""
    return str(np.float32(x)) if np.isfinite(np.float32(x)) else repr(float(x))


def _vec(v) -> str:
    return ", ".join(_num(x) for x in np.asarray(v).reshape(-1))


def _exact(v) -> str:
    """A float64 in full (for numbers derived from float32 ones, read back through float64 arithmetic)."""
    return ", ".join(repr(float(x)) for x in np.asarray(v, np.float64).reshape(-1))


def _el(parent, tag, **attrs):
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})


def _bsdf(parent, row: dict, ident: str):
    """The Mitsuba BSDF for one jaxrt material row, and the row it reads back as."""
    kind = row["kind"]
    albedo = row["albedo"]
    if kind in ("glass", "glass_fresnel"):
        b = _el(parent, "bsdf", type="dielectric", id=ident)
        _el(b, "float", name="int_ior", value=_num(row["ior"]))
        _el(b, "float", name="ext_ior", value="1")
        return dict(kind="glass_fresnel", albedo=[1.0, 1.0, 1.0], ior=float(np.float32(row["ior"])))
    if kind in ("dielectric", "rough_dielectric"):
        b = _el(parent, "bsdf", type="dielectric" if kind == "dielectric" else "roughdielectric", id=ident)
        _el(b, "float", name="int_ior", value=_num(row["ior"]))
        _el(b, "float", name="ext_ior", value="1")
        back = dict(kind=kind, ior=float(np.float32(row["ior"])))
        if kind == "dielectric":  # a smooth Mitsuba dielectric reads back as the report's Fresnel glass
            back = dict(kind="glass_fresnel", albedo=[1.0, 1.0, 1.0], ior=back["ior"])
        else:
            _el(b, "string", name="distribution", value="ggx")
            _el(b, "float", name="alpha", value=_num(row["alpha"]))
            back["alpha"] = float(np.float32(row["alpha"]))
        return back
    two = _el(parent, "bsdf", type="twosided", id=ident)
    if kind in ("conductor", "rough_conductor"):
        b = _el(two, "bsdf", type="conductor" if kind == "conductor" else "roughconductor")
        _el(b, "rgb", name="eta", value=_vec(row["eta"]))
        _el(b, "rgb", name="k", value=_vec(row["k"]))
        _el(b, "rgb", name="specular_reflectance", value=_vec(row["specular"]))
        back = dict(kind=kind, eta=list(row["eta"]), k=list(row["k"]), specular=list(row["specular"]))
        if kind == "rough_conductor":
            _el(b, "string", name="distribution", value="ggx")
            _el(b, "float", name="alpha", value=_num(row["alpha"]))
            back["alpha"] = float(np.float32(row["alpha"]))
        return back
    if kind == "plastic":
        b = _el(two, "bsdf", type="plastic")
        _el(b, "rgb", name="diffuse_reflectance", value=_vec(albedo))
        _el(b, "float", name="int_ior", value=_num(row["ior"]))
        _el(b, "float", name="ext_ior", value="1")
        return dict(kind="plastic", albedo=albedo, ior=float(np.float32(row["ior"])))
    if kind == "mirror":
        b = _el(two, "bsdf", type="conductor")
        _el(b, "string", name="material", value="none")
        _el(b, "rgb", name="specular_reflectance", value=_vec(albedo))
        return dict(kind="mirror", albedo=albedo)
    if kind == "semi_specular":
        b = _el(two, "bsdf", type="blendbsdf")
        weight = 1.0 - float(np.float32(row["reflectance"]))  # exact in float64
        _el(b, "float", name="weight", value=repr(weight))
        d = _el(b, "bsdf", type="diffuse")
        _el(d, "rgb", name="reflectance", value=_vec(albedo))
        c = _el(b, "bsdf", type="conductor")
        _el(c, "string", name="material", value="none")
        return dict(kind="semi_specular", albedo=albedo, reflectance=1.0 - weight)
    # diffuse, and every kind Mitsuba has no word for (the emitter's surface, other
    # helpers' kinds): a diffuse BSDF of its colour, the row itself in a parameter.
    b = _el(two, "bsdf", type="diffuse")
    _el(b, "rgb", name="reflectance", value=_vec(albedo if kind != "emitter" else (0.0, 0.0, 0.0)))
    return dict(kind="diffuse", albedo=albedo if kind != "emitter" else [0.0, 0.0, 0.0])


def _write_ply(path: str, points, faces, normals=None, uvs=None) -> None:
    cols = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        cols += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if uvs is not None:
        cols += [("u", "<f4"), ("v", "<f4")]
    v = np.zeros(len(points), dtype=cols)
    for k, axis in enumerate("xyz"):
        v[axis] = points[:, k]
        if normals is not None:
            v["n" + axis] = normals[:, k]
    if uvs is not None:
        v["u"], v["v"] = uvs[:, 0], uvs[:, 1]
    f = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", 3)])
    f["n"] = 3
    f["i"] = faces
    head = ["ply", "format binary_little_endian 1.0", "comment written by jaxrt export", f"element vertex {len(v)}"]
    head += [f"property float {name}" for name, _ in cols]
    head += [f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    with open(path, "wb") as out:
        out.write(("\n".join(head) + "\n").encode())
        out.write(v.tobytes())
        out.write(f.tobytes())


def _runs(ids: np.ndarray):
    """``(start, stop, value)`` for each run of equal values in ``ids``."""
    if not len(ids):
        return []
    cut = np.flatnonzero(np.diff(ids)) + 1
    starts = np.concatenate([[0], cut])
    stops = np.concatenate([cut, [len(ids)]])
    return [(int(a), int(b), int(ids[a])) for a, b in zip(starts, stops)]


def export_scene(preset, path, *, spp: int | None = None) -> list[str]:
    """Write ``preset`` (a :class:`jaxrt.Preset`) as the Mitsuba 3 file ``path``, meshes as PLY beside it.

    Args:
      preset: the scene, camera and settings to write (e.g. :func:`jaxrt.get_preset`).
      path: the ``.xml`` file; the PLY files go into its folder, named
        ``<stem>_<k>.ply``.
      spp: Mitsuba's ``sample_count`` (default: the samples of the settings'
        anti-aliasing when it covers every pixel, else 1).

    Returns:
      The paths written, the XML file first.

    The file renders in Mitsuba 3 as it stands and reads back through
    :func:`jaxrt.loaders.load_scene` as the same scene; ``docs/scene-files.md``
    says what each piece becomes and where the two renderers differ.
    """
    from ..scene import material_rows

    scene, camera, settings = preset.scene, preset.camera, preset.settings
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    stem = os.path.splitext(os.path.basename(path))[0]
    root = ET.Element("scene", version="3.0.0")
    root.append(ET.Comment(f" written by jaxrt export from {preset.name!r}: {preset.description} "))

    def extra(name, value):
        _el(root, "default", name=EXTRA + name, value=value)

    defaults = {}
    from ..settings import Settings

    for f in Settings.__dataclass_fields__:
        v = getattr(settings, f)
        if v != getattr(Settings(), f):
            defaults[f] = str(v) if f == "aa" else v
    extra("settings", json.dumps(defaults, sort_keys=True))
    if np.any(np.asarray(scene.ambient)):
        extra("ambient", _vec(scene.ambient))

    # Materials: one BSDF per row, in row order, so ids keep their rows.
    mats = scene.materials
    rows = [dict(kind=k, **{n: np.asarray(v[i], np.float64).tolist() for n, v in mats.params.items()})
            for i, k in enumerate(mats.kinds)]
    bsdfs = ET.Element("group")
    for i, row in enumerate(rows):
        back = _bsdf(bsdfs, row, f"mat{i}")
        kinds_a, a = material_rows([row])
        kinds_b, b = material_rows([back])
        same = kinds_a == kinds_b and all(np.array_equal(a[n].astype(np.float32), b[n].astype(np.float32)) for n in a)
        if not same:
            extra(f"bsdf_mat{i}", json.dumps(row))

    area = scene.area_light
    if area is not None:
        a = {k: np.asarray(getattr(area, k), np.float64).tolist() for k in ("corner", "edge_u", "edge_v", "power")}
        extra("area_light", json.dumps(dict(a, nx=area.nx, ny=area.ny, jittered=area.jittered)))

    # The integrator Mitsuba runs: direct light, or paths as deep as jaxrt's bounces.
    from .. import materials as registry

    if settings.integrator in ("path", "photon"):  # Mitsuba has no photon mapper: its path tracer
        integ = _el(root, "integrator", type="path")
        _el(integ, "integer", name="max_depth", value=settings.max_depth)
        _el(integ, "integer", name="rr_depth", value=settings.rr_depth)
    elif any(registry.get(k).continues for k in mats.kinds):
        integ = _el(root, "integrator", type="path")
        _el(integ, "integer", name="max_depth", value=settings.max_bounces + 1)
    else:
        _el(root, "integrator", type="direct")

    # The camera: Mitsuba's camera space is +x left, +y up; jaxrt's right, down.
    R = np.asarray(camera.rotation, np.float64)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = -R[:, 0], -R[:, 1], R[:, 2], np.asarray(camera.position, np.float64)
    fov = math.degrees(2 * math.atan(camera.width / 2 / float(camera.focal)))
    sensor = _el(root, "sensor", type="perspective")
    _el(sensor, "float", name="fov", value=repr(fov))
    _el(sensor, "string", name="fov_axis", value="x")
    t = _el(sensor, "transform", name="to_world")
    _el(t, "matrix", value=" ".join(_num(x) for x in m.reshape(-1)))
    if spp is None:
        aa = settings.aa
        spp = aa.samples if aa.scheme == "jittered" and not aa.edges_only else 1
    sampler = _el(sensor, "sampler", type="independent")
    _el(sampler, "integer", name="sample_count", value=spp)
    film = _el(sensor, "film", type="hdrfilm")
    _el(film, "integer", name="width", value=camera.width)
    _el(film, "integer", name="height", value=camera.height)
    _el(film, "rfilter", type="box")

    root.extend(list(bsdfs))

    written = [path]
    tri = scene.triangles
    points = np.asarray(tri.points)
    faces = np.asarray(tri.faces)
    normals = None if tri.normals is None else np.asarray(tri.normals)
    uvs = None if tri.uvs is None else np.asarray(tri.uvs)
    for k, (a, b, row) in enumerate(_runs(np.asarray(tri.material))):
        used, local = np.unique(faces[a:b], return_inverse=True)
        n = None if normals is None or not np.any(normals[used]) else normals[used]
        uv = None if uvs is None or not np.any(uvs[used]) else uvs[used]
        name = f"{stem}_{k:03d}.ply"
        # jaxrt's (v0, v1, v2) faces the way Mitsuba's (v0, v2, v1) does (see load_scene).
        _write_ply(os.path.join(folder, name), points[used], local.reshape(-1, 3)[:, [0, 2, 1]], n, uv)
        written.append(os.path.join(folder, name))
        shape = _el(root, "shape", type="ply")
        _el(shape, "string", name="filename", value=name)
        if n is None:
            _el(shape, "boolean", name="face_normals", value="true")
        _el(shape, "ref", id=f"mat{row}")
        if mats.kinds[row] == "emitter" and area is not None:
            e = _el(shape, "emitter", type="area")
            if settings.integrator in ("path", "photon"):
                # These integrators see the emitting surface itself: its own radiance (P / (pi A),
                # a one-sided Lambertian emitter of the light's power), which Mitsuba's area emitter is.
                radiance = np.asarray(mats.params["radiance"][row], np.float64)
            else:
                # The others light with the report's grid of isotropic points (power P): the
                # radiance whose emitter sends the same intensity straight down, P / (4 pi A).
                size = float(np.linalg.norm(np.cross(np.asarray(area.edge_u, np.float64),
                                                     np.asarray(area.edge_v, np.float64))))
                radiance = np.asarray(area.power, np.float64) / (4 * np.pi * size)
            _el(e, "rgb", name="radiance", value=_exact(radiance))

    sph = scene.spheres
    for c, r, row in zip(np.asarray(sph.center), np.asarray(sph.radius), np.asarray(sph.material)):
        shape = _el(root, "shape", type="sphere")
        _el(shape, "point", name="center", value=_vec(c))
        _el(shape, "float", name="radius", value=_num(r))
        _el(shape, "ref", id=f"mat{int(row)}")

    if area is None:
        e = _el(root, "emitter", type="point")
        _el(e, "point", name="position", value=_vec(scene.light.position))
        _el(e, "rgb", name="intensity", value=_exact(np.asarray(scene.light.power, np.float64) / (4 * np.pi)))
    if np.any(np.asarray(scene.void)):
        e = _el(root, "emitter", type="constant")
        _el(e, "rgb", name="radiance", value=_vec(scene.void))

    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return written
