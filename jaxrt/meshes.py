"""Triangle meshes from files: OBJ (with its MTL colours), PLY, STL, OFF, glTF/GLB.

Reading is trimesh's job (a well-kept library that knows the formats and
their quirks); this module turns what it reads into a validated, indexed
:class:`Mesh` and refuses what jaxrt cannot render with one line that names
the file and the fix. Nothing here touches JAX: a mesh becomes part of a
scene through :func:`jaxrt.scene.make_scene` (``meshes=``).

Vertices are kept shared (``vertices (V, 3)`` and ``faces (F, 3)``), with
vertex normals (smooth shading) and UVs when the file has them. trimesh is
asked not to "process" the mesh (no merging, no reordering), so face ``i``
here is face ``i`` of the file.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np

#: Extensions :func:`load_mesh` reads.
FORMATS = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")


class MeshError(ValueError):
    """A mesh file that cannot be rendered; the message names the file and the fix."""


@dataclass(frozen=True)
class Mesh:
    """An indexed triangle mesh, validated.

    Attributes:
      vertices: ``(V, 3)`` float64 positions.
      faces: ``(F, 3)`` int64 rows of ``vertices``, counter-clockwise seen from outside.
      normals: ``None`` or ``(V, 3)`` unit vertex normals (smooth shading).
      uvs: ``None`` or ``(V, 2)`` texture coordinates.
      face_colour: ``None`` or ``(F, 3)`` linear RGB diffuse colours (an OBJ's
        MTL ``Kd``, a PLY's face or vertex colours, a glTF base colour).
      name: where it came from (for messages).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    uvs: np.ndarray | None = None
    face_colour: np.ndarray | None = None
    name: str = "mesh"

    @property
    def triangles(self) -> np.ndarray:
        """``(F, 3, 3)`` corner positions."""
        return self.vertices[self.faces]

    def transformed(self, matrix) -> "Mesh":
        """The mesh under the 4x4 affine ``matrix`` (normals by its inverse transpose;
        a mirroring matrix flips the faces' winding so outside stays outside)."""
        m = np.asarray(matrix, np.float64)
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise MeshError(f"{self.name}: transform must be a finite 4x4 matrix, got shape {m.shape}")
        lin = m[:3, :3]
        det = np.linalg.det(lin)
        if abs(det) < 1e-300:
            raise MeshError(f"{self.name}: transform is singular (determinant 0); use a non-zero scale")
        v = self.vertices @ lin.T + m[:3, 3]
        n = None
        if self.normals is not None:
            n = self.normals @ np.linalg.inv(lin)
            n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        f = self.faces[:, ::-1] if det < 0 else self.faces
        return dataclasses.replace(self, vertices=v, faces=np.ascontiguousarray(f), normals=n)


def _colour(value, srgb: bool) -> np.ndarray | None:
    """An RGBA8 or float colour array as linear RGB in [0, 1].

    8-bit vertex and face colours (PLY, OFF) are sRGB-encoded like any 8-bit
    image; material colours (an MTL's ``Kd``, a glTF ``baseColorFactor``) are
    linear numbers that trimesh hands over as 8-bit, so they are only rescaled.
    """
    if value is None:
        return None
    c = np.asarray(value)
    if c.dtype.kind in "ui":
        c = c[..., :3].astype(np.float64)
        if srgb:
            from . import io

            return np.asarray(io.decode_srgb(c), np.float64)
        return c / 255.0
    return np.asarray(c[..., :3], np.float64)


def _face_colours(geom) -> np.ndarray | None:
    """Per-face diffuse colour from what trimesh read, or ``None`` if the file has none."""
    visual = getattr(geom, "visual", None)
    if visual is None:
        return None
    kind = getattr(visual, "kind", None)
    if kind == "face":
        return _colour(visual.face_colors, srgb=True)
    if kind == "vertex":
        vc = _colour(visual.vertex_colors, srgb=True)
        return vc[np.asarray(geom.faces)].mean(axis=1)
    material = getattr(visual, "material", None)
    if material is None:
        return None
    colour = None
    for attr in ("diffuse", "baseColorFactor", "main_color"):
        colour = getattr(material, attr, None)
        if colour is not None:
            break
    if colour is None:
        return None
    c = _colour(np.asarray(colour), srgb=False)
    return np.repeat(c.reshape(1, 3), len(geom.faces), axis=0)


def _one(geom, source: str) -> Mesh:
    vertices = np.asarray(geom.vertices, np.float64).reshape(-1, 3)
    faces = np.asarray(geom.faces).reshape(-1, 3)
    normals = np.asarray(geom.vertex_normals, np.float64) if "vertex_normals" in geom._cache else None
    uvs = getattr(getattr(geom, "visual", None), "uv", None)
    uvs = None if uvs is None else np.asarray(uvs, np.float64).reshape(-1, 2)
    return Mesh(vertices, faces, normals, uvs, _face_colours(geom), source)


def _file_normals(path: str, geom) -> bool:
    """Whether the file itself stores vertex normals (trimesh computes them on request otherwise)."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".obj":
        with open(path, "rb") as f:
            return any(line.startswith(b"vn ") for line in f)
    if ext == ".ply":
        with open(path, "rb") as f:
            header = f.read(1 << 16).split(b"end_header")[0]
        return any(line.split()[-1:] == [b"nx"] for line in header.splitlines() if line.startswith(b"property"))
    return "vertex_normals" in geom._cache


def validate(mesh: Mesh) -> Mesh:
    """Check a mesh for what would break a render; returns it (arrays as float64/int64) or raises :class:`MeshError`."""
    name = mesh.name
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"{name}: vertices must be (V, 3), got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"{name}: faces must be (F, 3) vertex indices (triangles), got shape {f.shape}")
    if len(f) == 0:
        raise MeshError(f"{name}: the mesh has no triangles; check the file (an empty or point-only mesh)")
    if f.dtype.kind not in "iu":
        raise MeshError(f"{name}: face indices must be integers, got {f.dtype}")
    bad = ~np.isfinite(v)
    if bad.any():
        i = int(np.argwhere(bad)[0][0])
        raise MeshError(f"{name}: vertex {i} is {v[i].tolist()}; every coordinate must be finite. "
                        "Repair or re-export the mesh")
    if f.min() < 0 or f.max() >= len(v):
        i = int(np.argwhere((f < 0) | (f >= len(v)))[0][0])
        raise MeshError(f"{name}: face {i} names vertex {f[i].tolist()}, but the mesh has {len(v)} vertices "
                        f"(0..{len(v) - 1}); the file is corrupt or its indices are 1-based")
    normals = mesh.normals
    if normals is not None:
        normals = np.asarray(normals, np.float64)
        length = np.linalg.norm(normals, axis=1) if normals.shape == v.shape else None
        if length is None or not np.isfinite(normals).all() or (length < 1e-12).any():
            normals = None  # unusable normals: shade flat rather than refuse the mesh
        else:
            normals = normals / length[:, None]
    uvs = mesh.uvs
    if uvs is not None and (np.asarray(uvs).shape != (len(v), 2) or not np.isfinite(uvs).all()):
        uvs = None
    return dataclasses.replace(mesh, vertices=v.astype(np.float64), faces=f.astype(np.int64),
                               normals=normals, uvs=uvs)


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a mesh file into a validated :class:`Mesh` (all of a multi-part file's triangles in one).

    Raises:
      MeshError: the file is missing, unreadable, malformed, of a format not
        in :data:`FORMATS`, empty, or has non-finite vertices or faces that
        name vertices it does not have.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise MeshError(f"{path}: unknown mesh format {ext or '(no extension)'!r}; use one of {', '.join(FORMATS)}")
    if not os.path.isfile(path):
        raise MeshError(f"{path}: no such mesh file; check the path")
    try:
        with open(path, "rb"):
            pass
    except OSError as e:
        raise MeshError(f"{path}: cannot read the mesh ({e.strerror}); check its permissions") from None
    if ext == ".obj":
        _check_obj_indices(path)
    try:
        import trimesh

        loaded = trimesh.load(path, process=False, force=None)
    except Exception as e:  # trimesh raises many kinds for malformed files
        reason = str(e).splitlines()[0][:200] if str(e) else type(e).__name__
        raise MeshError(f"{path}: not a readable {ext[1:].upper()} mesh ({reason}); re-export it") from None
    import trimesh

    if isinstance(loaded, trimesh.Scene):
        parts = []
        for node in loaded.graph.nodes_geometry:
            transform, geom_name = loaded.graph[node]
            geom = loaded.geometry[geom_name]
            if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
                continue
            has_normals = "vertex_normals" in geom._cache  # stored in the file, not computed
            g = geom.copy()
            g.apply_transform(transform)
            parts.append((g, has_normals))
        if not parts:
            raise MeshError(f"{path}: the file has no triangles; check it holds a surface mesh")
        meshes = [dataclasses.replace(_one(g, path), normals=np.asarray(g.vertex_normals, np.float64) if has else None)
                  for g, has in parts]
        return validate(_concatenate(meshes, path))
    if not isinstance(loaded, trimesh.Trimesh) or len(getattr(loaded, "faces", ())) == 0:
        raise MeshError(f"{path}: the file has no triangles; check it holds a surface mesh, not points or lines")
    mesh = _one(loaded, path)
    if not _file_normals(path, loaded):
        mesh = dataclasses.replace(mesh, normals=None)
    elif mesh.normals is None:
        mesh = dataclasses.replace(mesh, normals=np.asarray(loaded.vertex_normals, np.float64))
    return validate(mesh)


def _concatenate(meshes: list[Mesh], name: str) -> Mesh:
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    faces = np.concatenate([m.faces + o for m, o in zip(meshes, offsets)])
    normals = None
    if all(m.normals is not None for m in meshes):
        normals = np.concatenate([m.normals for m in meshes])
    uvs = np.concatenate([m.uvs for m in meshes]) if all(m.uvs is not None for m in meshes) else None
    colours = None
    if any(m.face_colour is not None for m in meshes):
        colours = np.concatenate([m.face_colour if m.face_colour is not None
                                  else np.full((len(m.faces), 3), 0.75) for m in meshes])
    return Mesh(np.concatenate([m.vertices for m in meshes]), faces, normals, uvs, colours, name)


def _check_obj_indices(path: str) -> None:
    """trimesh drops OBJ faces that name missing vertices without a word; refuse them here."""
    n_v = 0
    with open(path, "rb") as f:
        for lineno, raw in enumerate(f, 1):
            line = raw.strip()
            if line.startswith(b"v "):
                n_v += 1
            elif line.startswith(b"f "):
                for token in line.split()[1:]:
                    head = token.split(b"/")[0]
                    try:
                        idx = int(head)
                    except ValueError:
                        raise MeshError(f"{path}:{lineno}: face corner {token.decode(errors='replace')!r} "
                                        "is not a vertex index; fix or re-export the OBJ") from None
                    absolute = idx if idx > 0 else n_v + idx + 1
                    if idx == 0 or not 1 <= absolute <= n_v:
                        raise MeshError(f"{path}:{lineno}: face names vertex {idx}, but only {n_v} vertices "
                                        "are defined before it (OBJ indices start at 1); fix or re-export the OBJ")


__all__ = ["FORMATS", "Mesh", "MeshError", "load_mesh", "validate"]
