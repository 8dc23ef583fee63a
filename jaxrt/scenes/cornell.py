"""The course Cornell box ("TestModel.h" of the KTH lab), exact to the vertex.

See ``docs/conventions.md``: side ``L = 555`` mapped into ``[-1, 1]^3`` with
x and y flipped, so +y points down and the open side faces the camera at
``z = -1``.
"""

from __future__ import annotations

import numpy as np

L = 555.0

#: name -> linear RGB, the lab's colours.
COLOURS = {
    "red": (0.75, 0.15, 0.15),
    "yellow": (0.75, 0.75, 0.15),
    "green": (0.15, 0.75, 0.15),
    "cyan": (0.15, 0.75, 0.75),
    "blue": (0.15, 0.15, 0.75),
    "purple": (0.75, 0.15, 0.75),
    "white": (0.75, 0.75, 0.75),
}

#: Surface names in triangle order, with their colour.
SURFACES = (
    ("floor", "green"),
    ("left wall", "purple"),
    ("right wall", "yellow"),
    ("ceiling", "cyan"),
    ("back wall", "white"),
    ("short block", "red"),
    ("tall block", "blue"),
)

_BLOCK_ORDER = ("EBA", "EFB", "FDB", "FHD", "HCD", "HGC", "GEC", "EAC", "GFE", "GHF")


def _corners(a, b, c, d, e, f, g, h) -> dict[str, np.ndarray]:
    return {k: np.asarray(v, np.float64) for k, v in zip("ABCDEFGH", (a, b, c, d, e, f, g, h))}


def _to_unit_cube(p: np.ndarray) -> np.ndarray:
    p = p * (2.0 / L) - 1.0
    return p * np.array([-1.0, -1.0, 1.0])


def cornell_triangles() -> tuple[np.ndarray, list[str]]:
    """The 30 triangles ``(30, 3, 3)`` (float64, unit cube) and each one's surface name."""
    room = _corners((L, 0, 0), (0, 0, 0), (L, 0, L), (0, 0, L), (L, L, 0), (0, L, 0), (L, L, L), (0, L, L))
    room_faces = {
        "floor": ("CBA", "CDB"),
        "left wall": ("AEC", "CEG"),
        "right wall": ("FBD", "HFD"),
        "ceiling": ("EFG", "FHG"),
        "back wall": ("GDC", "GHD"),
    }
    short = _corners(
        (290, 0, 114), (130, 0, 65), (240, 0, 272), (82, 0, 225),
        (290, 165, 114), (130, 165, 65), (240, 165, 272), (82, 165, 225),
    )
    tall = _corners(
        (423, 0, 247), (265, 0, 296), (472, 0, 406), (314, 0, 456),
        (423, 330, 247), (265, 330, 296), (472, 330, 406), (314, 330, 456),
    )
    tris, names = [], []
    for name, faces in room_faces.items():
        for f in faces:
            tris.append([room[k] for k in f])
            names.append(name)
    for name, corners in (("short block", short), ("tall block", tall)):
        for f in _BLOCK_ORDER:
            tris.append([corners[k] for k in f])
            names.append(name)
    return _to_unit_cube(np.asarray(tris)), names


#: The lab's light and ambient constants.
LIGHT_POSITION = (0.0, -0.5, -0.7)
LIGHT_POWER = (14.0, 14.0, 14.0)
AMBIENT = (0.5, 0.5, 0.5)


#: The light opening of §11: a square hole in the ceiling, centred above the
#: lab's point light (x = 0, z = -0.7), of side 1/6 of the box side (2 units),
#: the size of the report's light grid.
OPENING_CENTRE = (0.0, -0.7)
OPENING_SIDE = 2.0 / 6.0
#: The light grid sits this far below the ceiling plane, so that shadow rays
#: ending on a light do not touch the emitter that closes the opening.
LIGHT_DROP = 1e-3


def _rectangle(x0, x1, z0, z1, y=-1.0, normal_y=1.0) -> list:
    """Two triangles covering ``[x0, x1] x [z0, z1]`` at height ``y``, wound so that
    ``normalize(cross(v2 - v0, v1 - v0))`` points along ``normal_y`` in y."""
    p = lambda x, z: np.array([x, y, z])  # noqa: E731
    tris = [[p(x0, z0), p(x1, z0), p(x1, z1)], [p(x0, z0), p(x1, z1), p(x0, z1)]]
    out = []
    for v0, v1, v2 in tris:
        n = np.cross(v2 - v0, v1 - v0)
        out.append([v0, v1, v2] if n[1] * normal_y > 0 else [v0, v2, v1])
    return out


def opening_bounds(centre=OPENING_CENTRE, side=OPENING_SIDE) -> tuple[float, float, float, float]:
    """``(x0, x1, z0, z1)`` of the light opening."""
    (cx, cz), h = centre, side / 2
    return cx - h, cx + h, cz - h, cz + h


def ceiling_with_opening(bounds=None) -> tuple[np.ndarray, np.ndarray]:
    """The ceiling with a rectangular hole (8 triangles) and the emitter closing it (2).

    Normals point down into the room (+y), like the lab's ceiling triangles.
    """
    x0, x1, z0, z1 = bounds or opening_bounds()
    ceiling = (
        _rectangle(-1, 1, -1, z0) + _rectangle(-1, 1, z1, 1)
        + _rectangle(-1, x0, z0, z1) + _rectangle(x1, 1, z0, z1)
    )
    return np.asarray(ceiling), np.asarray(_rectangle(x0, x1, z0, z1))


#: §12's closed room: walls, floor and ceiling run on to this z, where a front
#: wall closes the room behind the camera (at z = -3).
FRONT_Z = -3.5
#: The fixture hangs this far below the ceiling around the opening.
FIXTURE_DEPTH = 0.06


def _quad(a, b, c, d, inward) -> list:
    """Two triangles for the planar quad ``a b c d``, wound so the normal
    ``normalize(cross(v2 - v0, v1 - v0))`` has a positive dot with ``inward``."""
    a, b, c, d = (np.asarray(p, np.float64) for p in (a, b, c, d))
    out = []
    for v0, v1, v2 in ((a, b, c), (a, c, d)):
        n = np.cross(v2 - v0, v1 - v0)
        out.append([v0, v1, v2] if n @ np.asarray(inward) > 0 else [v0, v2, v1])
    return out


def room_extension() -> list[tuple[str, np.ndarray]]:
    """Triangles that extend the room from ``z = -1`` to ``FRONT_Z`` and close it."""
    z0, z1 = FRONT_Z, -1.0
    parts = {
        "floor": _quad((-1, 1, z0), (1, 1, z0), (1, 1, z1), (-1, 1, z1), (0, -1, 0)),
        "ceiling": _quad((-1, -1, z0), (1, -1, z0), (1, -1, z1), (-1, -1, z1), (0, 1, 0)),
        "left wall": _quad((-1, -1, z0), (-1, 1, z0), (-1, 1, z1), (-1, -1, z1), (1, 0, 0)),
        "right wall": _quad((1, -1, z0), (1, 1, z0), (1, 1, z1), (1, -1, z1), (-1, 0, 0)),
        "front wall": _quad((-1, -1, z0), (1, -1, z0), (1, 1, z0), (-1, 1, z0), (0, 0, 1)),
    }
    return [(name, np.asarray(t)) for name, tris in parts.items() for t in tris]


def light_fixture(bounds=None, depth=FIXTURE_DEPTH) -> np.ndarray:
    """Four thin panels hanging around the opening, facing inwards and outwards."""
    x0, x1, z0, z1 = bounds or opening_bounds()
    y0, y1 = -1.0, -1.0 + depth
    tris = []
    tris += _quad((x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (0, 0, -1))
    tris += _quad((x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1), (0, 0, 1))
    tris += _quad((x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0), (-1, 0, 0))
    tris += _quad((x1, y0, z0), (x1, y0, z1), (x1, y1, z1), (x1, y1, z0), (1, 0, 0))
    return np.asarray(tris)
