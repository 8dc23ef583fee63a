"""Surface records and spawn offsets (jaxrt.shading) on meshes at any scale and position."""

import numpy as np
import pytest

import jaxrt
from jaxrt.meshes import Mesh
from jaxrt.scene import make_material, make_scene

SIZE = 32
#: The ambient term N of the acne test: a self-shadowed pixel shows exactly this.
AMBIENT = 0.1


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
    # Power grows with the square of the scale, so the direct light D is about the same at every scale.
    scene = make_scene(meshes=[(mesh, 0)], materials=[make_material("diffuse", (1.0, 1.0, 1.0))],
                       light_position=light, light_power=[14.0 * scale**2] * 3, ambient=[AMBIENT] * 3)
    eye = 2.0 * normal + np.array([0.0, 0.0, -2.0])
    camera = jaxrt.look_at(jaxrt.make_camera(SIZE, SIZE, position=eye * scale + offset), offset)
    image = np.asarray(jaxrt.render(scene, camera, jaxrt.Settings(shadows=True)))[..., 0]
    # The light is in front of every point of the plane (cos > 0 everywhere) and nothing else is in
    # its way, so a pixel on the plane is ambient + D > ambient, a miss is 0, and a pixel at
    # exactly the ambient term (rho N, rho = 1) is one whose shadow ray hit its own surface.
    on_plane = image > 0
    assert on_plane.mean() > 0.3  # the plane fills the view: the test looks at something
    acne = on_plane & (image <= np.float32(AMBIENT))
    assert acne.sum() == 0, f"{acne.sum()} of {on_plane.sum()} lit pixels shadow themselves"
    assert image[on_plane].min() > 1.5 * AMBIENT  # the direct light is resolved above the ambient term


def test_smooth_shading_of_a_tessellated_sphere_is_the_sphere_normal():
    """Vertex normals ``v / r`` of a sphere mesh centred at 0, interpolated at ``p = sum b_k v_k``,
    give ``normalize(p)``: the analytic normal of the sphere through the hit, exactly in exact
    arithmetic, while the facets' own normals are off by up to about half an edge's angle."""
    import trimesh

    from jaxrt.aov import render_aovs

    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.8)  # 320 faces, edges of ~0.3 rad
    v = np.asarray(ball.vertices, np.float64)
    smooth = Mesh(v, np.asarray(ball.faces), normals=v / np.linalg.norm(v, axis=1, keepdims=True))
    camera = jaxrt.make_camera(SIZE, SIZE)
    scene = make_scene(meshes=[(smooth, 0)], materials=[make_material()])
    aov = render_aovs(scene, camera, ["normal", "position"])
    hit = np.linalg.norm(aov["normal"], axis=-1) > 0
    assert hit.mean() > 0.1
    p = aov["position"][hit].astype(np.float64)
    error = np.linalg.norm(aov["normal"][hit] - p / np.linalg.norm(p, axis=1, keepdims=True), axis=1)
    # float32 barycentrics and normals: a few ulps of the unit normal (1e-4 leaves a margin of ~100).
    assert error.max() < 1e-4, error.max()
    # What the test tells apart: flat shading's facet normals are this far from the sphere's at
    # the facets' corners (float64, from the mesh itself).
    corners = v[np.asarray(ball.faces)]
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) * np.sign(np.sum(n * corners[:, 0], axis=1, keepdims=True))
    facet = np.linalg.norm(n[:, None] - corners / np.linalg.norm(corners, axis=2, keepdims=True), axis=2)
    assert facet.max() > 0.05
