"""Surface records and spawn offsets (jaxrt.shading) on meshes at any scale and position."""

import numpy as np
import pytest

import jaxrt
from jaxrt.meshes import Mesh
from jaxrt.scene import make_material, make_scene

SIZE = 32


def _tilted_plane(n=6):
    """An ``n x n`` grid of quads (``2 n^2`` triangles) in a tilted plane through the origin, side 2:
    coordinates that are no round numbers, as a real model's are."""
    u = np.array([1.0, 0.31, 0.17])
    v = np.cross(u, [0.2, -1.0, 0.1])
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    s = np.linspace(-1, 1, n + 1)
    pts = np.array([a * u + b * v for a in s for b in s])
    faces = []
    for i in range(n):
        for j in range(n):
            k = i * (n + 1) + j
            faces += [[k, k + 1, k + n + 2], [k, k + n + 2, k + n + 1]]
    return pts, np.array(faces), np.cross(u, v)


# Scale and translation: small, large, far from the origin, and both (the 1e-3, 1e3, 1e4).
@pytest.mark.parametrize("scale, shift", [(1e-3, 0.0), (1e3, 0.0), (1.0, 1e4), (1e3, 1e4)])
def test_a_lit_plane_shadows_no_pixel_of_itself(scale, shift):
    pts, faces, normal = _tilted_plane()
    if normal[1] > 0:  # the lit side up (-y): the light sits above it
        normal = -normal
    offset = np.array([shift, -0.5 * shift, 0.25 * shift])
    # One small triangle under the plane, far out of the light's and the camera's way: with it the
    # plane no longer has the whole scene on one side, so the shadow culling
    # (jaxrt.accel.culling.shadow_keep) keeps the plane's triangles and the shadow rays test them.
    below = 30.0 * (pts[-1] - pts[0]) / np.linalg.norm(pts[-1] - pts[0]) - 0.5 * normal + 0.1 * np.eye(3)
    pts = np.concatenate([pts, below])
    faces = np.concatenate([faces, [[len(pts) - 3, len(pts) - 2, len(pts) - 1]]])
    mesh = Mesh(pts * scale + offset, faces)
    # The light low over the plane (about 20 degrees up at the far edge): grazing shadow rays,
    # where acne shows first; the camera sees the plane from the light's side.
    light = (0.2 * np.array([1, 0, 0]) + 0.6 * normal) * scale + offset
    scene = make_scene(meshes=[(mesh, 0)], materials=[make_material("diffuse", (1.0, 1.0, 1.0))],
                       light_position=light, ambient=(0.0, 0.0, 0.0))
    eye = 2.0 * normal + np.array([0.0, 0.0, -2.0])
    camera = jaxrt.look_at(jaxrt.make_camera(SIZE, SIZE, position=eye * scale + offset), offset)
    lit = np.asarray(jaxrt.render(scene, camera, jaxrt.Settings(shadows=False)))[..., 0]
    shadowed = np.asarray(jaxrt.render(scene, camera, jaxrt.Settings(shadows=True)))[..., 0]
    on_plane = lit > 0
    assert on_plane.mean() > 0.3  # the plane fills the view: the test looks at something
    acne = on_plane & (shadowed < lit)
    assert acne.sum() == 0, f"{acne.sum()} of {on_plane.sum()} lit pixels shadow themselves"
