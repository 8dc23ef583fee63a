"""The direct-light frame with culling, and the culling tests themselves.

``render_points`` with ``in_pixel=True`` lets the brute-force intersector skip
triangles no camera ray of a chunk's rows can meet, and shadow rays skip
triangles no segment can cross (``jaxrt.accel.culling``): the frame must be
what it is without culling.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

import jaxrt
from jaxrt import accel
from jaxrt.camera import pixel_centres

W, H = 40, 32


def _both(scene, camera, settings):
    """The frame through render_image (in chunks of 4 rows: camera culling per chunk),
    and every pixel at once through render_points without the in-pixel promise
    (no camera culling)."""
    ids = jnp.arange(camera.width * camera.height, dtype=jnp.int32)

    @jax.jit
    def vector_path(scene, camera):
        px, py = pixel_centres(ids, camera.width)
        return jaxrt.render_points(scene, camera, settings, px, py, ids, 0)

    chunked = settings.replace(chunk_size=4 * W)
    new = jax.jit(lambda scene, camera: jaxrt.render_image(scene, camera, chunked))(scene, camera)
    return np.asarray(new).reshape(-1, 3), np.asarray(vector_path(scene, camera))


def _emitter_scene():
    # The Cornell box with its two back-wall triangles turned into an emitter
    # and a sphere added: every branch of the component path at once.
    p = jaxrt.get_preset("cornell", W, H)
    tri = p.scene.triangles
    back = np.argsort(np.asarray(tri.vertices)[:, :, 2].mean(axis=1))[-2:]  # deepest two
    material = np.asarray(tri.material).copy()
    n_mat = p.scene.materials.count
    material[back] = n_mat
    rows = [dict(kind="diffuse", albedo=tuple(map(float, a))) for a in np.asarray(p.scene.materials.albedo)]
    scene = jaxrt.make_scene(
        triangles=np.asarray(tri.vertices), triangle_material=material,
        spheres_center=[[0.0, 0.0, 0.0]], spheres_radius=[0.2], spheres_material=[0],
        materials=[jaxrt.make_material(**r) for r in rows] + [jaxrt.make_material("emitter", (1.0, 1.0, 1.0))],
        light_position=np.asarray(p.scene.light.position), light_power=np.asarray(p.scene.light.power),
    )
    return scene, p.camera, p.settings


CASES = {
    "cornell": lambda: (lambda p: (p.scene, p.camera, p.settings))(jaxrt.get_preset("cornell", W, H)),
    "cornell physical": lambda: (lambda p: (p.scene, p.camera, p.settings.replace(model="physical")))(
        jaxrt.get_preset("cornell", W, H)),
    "flat": lambda: (lambda p: (p.scene, p.camera, p.settings))(jaxrt.get_preset("fig02", W, H)),
    "no shadows": lambda: (lambda p: (p.scene, p.camera, p.settings))(jaxrt.get_preset("fig07", W, H)),
    "spheres, inverse": lambda: (lambda p: (p.scene, p.camera, p.settings.replace(method="inverse")))(
        jaxrt.get_preset("fig15", W, H)),
    "emitter and sphere": _emitter_scene,
}


@pytest.mark.parametrize("case", list(CASES))
def test_culling_changes_no_pixel(case):
    scene, camera, settings = CASES[case]()
    new, old = _both(scene, camera, settings)
    assert np.isfinite(new).all() and new.shape == (W * H, 3)
    assert np.ptp(new) > 0.1  # a real picture, not a constant
    # Culling removes only triangles no ray can meet; only the fusions around
    # the formulas differ (chunks of 160 pixels against one of 1280), and XLA
    # may contract a multiply-add in one and not the other: a few float32 ulps
    # of colours of order 1.
    np.testing.assert_allclose(new, old, rtol=1e-6, atol=1e-6)


def test_emitter_pixels_show_the_light_power():
    scene, camera, settings = _emitter_scene()
    new, _ = _both(scene, camera, settings)
    power = np.asarray(scene.light.power)
    is_power = np.all(new == power, axis=1)
    assert 0.05 < is_power.mean() < 0.9  # the back wall is part of the frame, not all of it


# --------------------------------------------------------------------------
# Culling (accel.culling.camera_keep, accel.culling.shadow_keep)
# --------------------------------------------------------------------------


def test_culling_in_the_cornell_box_drops_walls_for_shadows_and_blocks_above_them():
    p = jaxrt.get_preset("cornell", 500, 500)
    shadow = np.asarray(jax.jit(accel.culling.shadow_keep)(p.scene, p.scene.light.position, p.camera.position))
    # The light is inside the closed room: no wall can shadow anything; the
    # two blocks (10 triangles each) can.
    walls = np.arange(10)
    assert not shadow[walls].any() and shadow[10:].all()
    rows = jax.jit(accel.culling.camera_keep)
    top = np.asarray(rows(p.scene, p.camera, jnp.float32(0), jnp.float32(130)))
    bottom = np.asarray(rows(p.scene, p.camera, jnp.float32(375), jnp.float32(500)))
    assert top.sum() < 10 < bottom.sum() < 30  # rows above the blocks meet none of them


@jax.jit
def _camera_check(scene, camera, px, py, y0, y1):
    o, d = jaxrt.camera.primary_rays(camera, px, py)
    return accel.BruteForce("moller-trumbore").closest(scene, o, d).prim, accel.culling.camera_keep(scene, camera, y0, y1)


@jax.jit
def _blocked(scene, light, ends):
    return accel.BruteForce("moller-trumbore").occluded(scene, light, ends - light, jnp.full(ends.shape[0], 1 - 1e-4))


@given(seed=st.integers(0, 2**31 - 1), y0=st.floats(0, 60), span=st.floats(0.5, 20))
@hsettings(max_examples=60, deadline=None)
def test_camera_culling_keeps_every_triangle_a_ray_of_the_rows_hits(seed, y0, span):
    rng = np.random.default_rng(seed)
    # Triangles all around the camera, some behind it and some crossing its plane.
    tris = rng.uniform(-3, 3, (24, 3, 3)).astype(np.float32)
    camera = jaxrt.make_camera(64, 64, position=(0.0, 0.0, -2.0), yaw=0.3, focal=50.0)
    scene = jaxrt.make_scene(triangles=tris, triangle_material=np.zeros(24, int), materials=[jaxrt.make_material()])
    y1 = min(64.0, y0 + span)
    px = rng.uniform(0, 64, 4000).astype(np.float32)
    py = rng.uniform(y0, y1, 4000).astype(np.float32)
    py[:64] = y0
    py[64:128] = y1  # the band's edges too
    prim, keep = _camera_check(scene, camera, jnp.asarray(px), jnp.asarray(py), jnp.float32(y0), jnp.float32(y1))
    prim, keep = np.asarray(prim), np.asarray(keep)
    hit_prims = set(prim[prim >= 0].tolist())
    assert hit_prims <= set(np.nonzero(keep)[0].tolist())


@given(seed=st.integers(0, 2**31 - 1))
@hsettings(max_examples=40, deadline=None)
def test_shadow_culling_keeps_every_triangle_that_blocks_a_segment(seed):
    rng = np.random.default_rng(seed)
    # The Cornell box's five walls (10 triangles, never blockers for a light
    # inside) and loose triangles inside it (which may be).
    box = np.asarray(jaxrt.get_preset("cornell", 8, 8).scene.triangles.vertices)[:10]
    inner = rng.uniform(-0.9, 0.9, (8, 3, 3)).astype(np.float32)
    tris = np.concatenate([box, inner])
    scene = jaxrt.make_scene(triangles=tris, triangle_material=np.zeros(len(tris), int),
                             materials=[jaxrt.make_material()])
    light = jnp.asarray(rng.uniform(-0.95, 0.95, 3), jnp.float32)
    # Segment ends on the triangles' surfaces (random barycentrics), from the light.
    k = rng.integers(0, len(tris), 3000)
    b = rng.dirichlet(np.ones(3), 3000).astype(np.float32)
    ends = np.einsum("nk,nkj->nj", b, tris[k])
    keep = np.asarray(jax.jit(accel.culling.shadow_keep)(scene, light, jnp.asarray([0.0, 0.0, -0.95])))  # viewer inside too
    for j in np.nonzero(~keep)[0]:  # each culled triangle alone blocks nothing
        alone = jaxrt.make_scene(triangles=tris[j:j + 1], triangle_material=[0], materials=[jaxrt.make_material()])
        assert not np.asarray(_blocked(alone, light, jnp.asarray(ends))).any()
    assert not keep[:10].any()  # the walls of the box are culled


def _cube(half=0.5):
    c = np.array([[x, y, z] for x in (-half, half) for y in (-half, half) for z in (-half, half)], np.float32)
    faces = []
    for axis in range(3):
        for sign in (-half, half):
            quad = [i for i in range(8) if c[i, axis] == sign]
            a, b, cc, d = (c[i] for i in quad)  # corners 0, 1, 2, 3 of the face: (a, b, d) and (a, d, cc)
            faces += [[a, b, d], [a, d, cc]]
    return np.asarray(faces, np.float32)


def test_a_box_lit_inside_and_seen_outside_keeps_its_walls_and_its_shadow():
    # The camera outside a closed box, the light inside: every outer face is
    # in shadow. Culling by the light's side alone would light them; the
    # viewer's side keeps the faces the camera sees.
    tris = _cube()
    scene = jaxrt.make_scene(triangles=tris, triangle_material=np.zeros(len(tris), int),
                             materials=[jaxrt.make_material()], light_position=(0.0, 0.1, 0.0),
                             ambient=(0.1, 0.1, 0.1))
    camera = jaxrt.make_camera(W, H, position=(0.3, 0.2, -3.0))
    settings = jaxrt.Settings()
    keep = np.asarray(jax.jit(accel.culling.shadow_keep)(scene, scene.light.position, camera.position))
    assert keep.any()
    new, old = _both(scene, camera, settings)
    np.testing.assert_allclose(new, old, rtol=1e-6, atol=1e-6)  # as in the test above
    seen = np.asarray(old).max(axis=1) > 0
    assert seen.mean() > 0.1
    np.testing.assert_allclose(new[seen], 0.1 * 0.75, rtol=1e-5)  # ambient only: albedo 0.75 x 0.1


def test_gradients_flow_through_the_component_path():
    # Reverse mode through the culled loops (their trip counts are run-time
    # values, but they carry no differentiable value): the image is linear in
    # the light's power, so the gradient must equal a finite difference up to
    # float32 rounding of a sum of ~2000 terms of order 1 (1e-3 relative).
    p = jaxrt.get_preset("fig14", 24, 24)
    light = p.scene.light

    def total(position, power):
        scene = p.scene.replace(light=light.__class__(position, power))
        return jnp.sum(jaxrt.render_image(scene, p.camera, p.settings))

    d_position, d_power = jax.jit(jax.grad(total, argnums=(0, 1)))(light.position, light.power)
    assert np.isfinite(np.asarray(d_position)).all() and np.abs(np.asarray(d_position)).max() > 0
    step = jnp.asarray([1.0, 0.0, 0.0])
    value = jax.jit(total)  # (jitted: eager frames compile every op on its own)
    fd = (value(light.position, light.power + step) - value(light.position, light.power - step)) / 2
    np.testing.assert_allclose(float(d_power[0]), float(fd), rtol=1e-3)
