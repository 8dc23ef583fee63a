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
