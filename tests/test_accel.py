"""accel.py: the fast kernels answer what the plain reference kernels answer.

``accel.Reference`` (vmap of the one-ray functions of ``geometry``) is
the reference. The fast kernel differs from it only in ways the docstring of
``accel.BruteForce`` lists, and each tolerance below says which one it
allows for. Shapes are fixed per test so every kernel compiles once.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxrt
from jaxrt import accel, camera as cam, shading
from jaxrt.render import render
from tests._jaxpr import scopes_of

METHODS = ("inverse", "moller-trumbore")
SIZE = 48  # Cornell-preset ray batches: 2304 rays

#: Relative tolerance on t. Packing the primitive id into the low ``k``
#: mantissa bits (k = 5 for the 32 primitives of fig. 15) leaves t up to
#: 2**-(23 - k) = 3.8e-6 short; 2**-17 is that plus a float32 rounding margin
#: of the two kernels' different formulas (a few 1e-7).
T_RTOL = 2.0**-17
#: Absolute tolerance on the distance t |d|, as a fraction of the scene's
#: size: a hit close to its ray's origin (a shadow ray leaving a corner) is
#: at t << 1, and then the rounding of the coordinates (a few 1e-7 of the
#: scene's size) dominates, not t's own.
T_ATOL_SCENE = 2.0**-19


def _cornell_rays(name):
    p = jaxrt.get_preset(name, SIZE, SIZE)
    pix = jnp.arange(SIZE * SIZE, dtype=jnp.int32)
    o, d = cam.primary_rays(p.camera, (pix % SIZE) + 0.5, (pix // SIZE) + 0.5)
    return p.scene, o, d


_closest = {
    (k, m): jax.jit(lambda s, o, d, k=k, m=m: accel.make_intersector(k, m).closest(s, o, d))
    for k in ("plain", "fast") for m in METHODS
}
_occluded = {
    (k, m): jax.jit(lambda s, o, d, t, k=k, m=m: accel.make_intersector(k, m).occluded(s, o, d, t))
    for k in ("plain", "fast") for m in METHODS
}


def _assert_same_hits(plain, fast, max_ties):
    """Where the plain kernel hits, the fast one hits at the same t; where the
    primitive differs it is a tie (same t) or a crack of the plain kernel."""
    pt, pp = np.asarray(plain.t), np.asarray(plain.prim)
    ft, fp = np.asarray(fast.t), np.asarray(fast.prim)
    np.testing.assert_array_equal(fp < 0, np.isinf(ft))
    hit = np.isfinite(pt)
    assert np.isfinite(ft[hit]).all(), "the fast kernel missed a primitive the plain kernel hit"
    np.testing.assert_allclose(ft[hit], pt[hit], rtol=T_RTOL, atol=T_ATOL_SCENE)  # |d| = 1, size 1
    # A ray through an edge shared by two primitives (or a room corner) meets
    # both at the same t, and each kernel breaks that tie its own way.
    different = (fp != pp).mean()
    assert different <= max_ties, f"{100 * different:.2f} % of rays picked another primitive"


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", ["fig14", "fig15"])
def test_camera_rays_match_plain_kernel(name, method):
    scene, o, d = _cornell_rays(name)
    plain = _closest["plain", method](scene, o, d)
    fast = _closest["fast", method](scene, o, d)
    assert o.shape == (3,)  # the shared-origin path
    # Pixel centres of a square image run exactly along the box's diagonals
    # and corners, where two primitives are at the same t. None differ at
    # 48 x 48 since geometry got the same edge slack as accel (0.3 % before);
    # 1 % (23 rays) leaves room for other tie-breaks without hiding a real
    # error, which would take whole faces. Ties must have the same t (above).
    _assert_same_hits(plain, fast, max_ties=0.01)
    assert (np.asarray(fast.prim) >= scene.triangles.count).any() == scene.has_spheres


@pytest.mark.parametrize("method", METHODS)
def test_shadow_rays_match_plain_kernel(method):
    scene, o, d = _cornell_rays("fig15")
    srf = shading.surface(scene, o, d, _closest["plain", method](scene, o, d))
    origin = shading.spawn(srf.point, srf.normal, srf.t).stack()
    to_light = scene.light.position - origin
    dist = jnp.linalg.norm(to_light, axis=-1)
    toward = to_light / dist[:, None]
    # The same segments three ways: as direct_light traces them (from the
    # light, L + t (origin - L) for t < 1), from the light with unit
    # directions, and from the surface (one origin per ray).
    light = scene.light.position
    for o_, d_, t_max in ((light, origin - light, jnp.ones_like(dist)), (light, -toward, dist), (origin, toward, dist)):
        plain = np.asarray(_occluded["plain", method](scene, o_, d_, t_max))
        fast = np.asarray(_occluded["fast", method](scene, o_, d_, t_max))
        assert 0.05 < plain.mean() < 0.95  # the frame has both light and shadow
        # Points in the room's concave corners lie on two walls within
        # rounding, so whether the other wall shadows them is a tie (none
        # seen at 48 x 48, a few per 64 x 64 frame before geometry's edge
        # slack): 1 %, far below a wrong shadow's tens of percent.
        assert (plain != fast).mean() <= 0.01
    # closest() with one origin per ray, too.
    _assert_same_hits(_closest["plain", method](scene, origin, toward),
                      _closest["fast", method](scene, origin, toward), max_ties=0.01)


def test_separate_carry_matches_packed_and_keeps_exact_t():
    scene, o, d = _cornell_rays("fig15")
    plain = _closest["plain", "moller-trumbore"](scene, o, d)
    sep = jax.jit(lambda s, o, d: accel.BruteForce("moller-trumbore", pack=False).closest(s, o, d))(scene, o, d)
    _assert_same_hits(plain, sep, max_ties=0.01)
    hit = np.isfinite(np.asarray(plain.t))
    # Without packing only the float32 rounding of two arrangements of the
    # same triple products remains (11 ulps seen): 16 ulps, 8x tighter than
    # T_RTOL, whose slack is for the packing.
    np.testing.assert_allclose(np.asarray(sep.t)[hit], np.asarray(plain.t)[hit], rtol=16 * 2.0**-24)


# --------------------------------------------------------------------------
# Random scenes and rays (hypothesis), away from edges, tangents and ties
# --------------------------------------------------------------------------

N_TRI, N_SPH, N_RAYS = 6, 2, 256


def _random_case(seed, scale, shared):
    rng = np.random.default_rng(seed)
    c = rng.uniform(-2, 2, 3) * scale
    tris = c + scale * rng.uniform(-1, 1, (N_TRI, 3, 3))
    centres = c + scale * rng.uniform(-1, 1, (N_SPH, 3))
    radii = scale * rng.uniform(0.1, 0.5, N_SPH)
    scene = jaxrt.make_scene(triangles=tris, spheres_center=centres, spheres_radius=radii,
                             materials=[jaxrt.make_material()])
    o = c + scale * rng.uniform(-3, 3, (1 if shared else N_RAYS, 3))
    target = c + scale * rng.uniform(-1, 1, (N_RAYS, 3))
    # Not unit length: t is in units of |d| and both kernels must agree on that.
    d = (target - o) * rng.uniform(0.5, 2.0, (N_RAYS, 1)) / scale
    o = o[0] if shared else o
    return scene, np.asarray(o, np.float32), np.asarray(d, np.float32)


def _clear_rays(scene, o, d, scale):
    """Rays whose answer does not hinge on rounding (float64, Cramer's rule):
    not within 1e-3 of a triangle's edge (barycentric), of grazing a sphere,
    of a tie between the two nearest hits, or of a surface at their own
    origin, and not within 3 degrees of a triangle's plane (a grazing ray's t
    comes from a plane distance that cancels by 1 / cos: at cos 0.05 that is
    20 float32 ulps, still inside T_RTOL). Returns the mask and the nearest t."""
    v = np.asarray(scene.triangles.vertices, np.float64)
    o = np.broadcast_to(np.asarray(o, np.float64), d.shape)[:, None]
    d = np.asarray(d, np.float64)[:, None]
    e1, e2 = v[None, :, 1] - v[None, :, 0], v[None, :, 2] - v[None, :, 0]
    p = np.cross(d, e2)
    det = np.sum(e1 * p, -1)
    s = o - v[None, :, 0]
    q = np.cross(s, e1)
    u, w, t = np.sum(s * p, -1) / det, np.sum(d * q, -1) / det, np.sum(e2 * q, -1) / det
    n = np.cross(e1, e2)
    cos = np.abs(np.sum(n * d, -1)) / (np.linalg.norm(n, axis=-1) * np.linalg.norm(d, axis=-1))
    margin = np.minimum(np.minimum(u, w), 1 - u - w)
    near = margin > -1e-3  # inside or nearly: these t values matter
    clear = ~(near & (margin < 1e-3) & (t > 0)).any(1) & ~(near & (cos < 0.05)).any(1)
    t_tri = np.where((margin >= 0) & (t > 0), t, np.inf)
    cen = np.asarray(scene.spheres.center, np.float64)[None]
    r = np.asarray(scene.spheres.radius, np.float64)[None]
    oc = o - cen
    a = np.sum(d * d, -1)
    b = np.sum(oc * d, -1)
    disc = b * b - a * (np.sum(oc * oc, -1) - r * r)
    clear &= ~(np.abs(disc) < 1e-3 * a * r * r).any(1)
    root = np.sqrt(np.maximum(disc, 0))
    t0, t1 = (-b - root) / a, (-b + root) / a
    t_sph = np.where(disc >= 0, np.where(t0 > 0, t0, np.where(t1 > 0, t1, np.inf)), np.inf)
    length = np.sqrt(a)  # (N, 1): distances are t |d|
    at_origin = np.concatenate([np.where(near, np.abs(t), np.inf), np.where(disc >= 0, np.abs(t0), np.inf),
                                np.where(disc >= 0, np.abs(t1), np.inf)], 1) * length < 1e-3 * scale
    clear &= ~at_origin.any(1)
    all_t = np.sort(np.concatenate([t_tri, t_sph], 1), 1)
    with np.errstate(invalid="ignore"):  # inf - inf for rays that miss everything: not a tie
        clear &= ~(np.isfinite(all_t[:, 0]) & (all_t[:, 1] - all_t[:, 0] < 1e-3 * all_t[:, 0]))
    return clear, all_t[:, 0]


@settings(max_examples=30)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-2, 1.0, 1e2]), shared=st.booleans(),
       method=st.sampled_from(METHODS))
def test_random_scenes_match_plain_kernel_away_from_edges(seed, scale, shared, method):
    scene, o, d = _random_case(seed, scale, shared)
    clear, t_ref = _clear_rays(scene, o, d, scale)
    assert clear.mean() > 0.5  # the filter leaves most rays: the test checks something
    plain = _closest["plain", method](scene, o, d)
    fast = _closest["fast", method](scene, o, d)
    pt, pp = np.asarray(plain.t)[clear], np.asarray(plain.prim)[clear]
    ft, fp = np.asarray(fast.t)[clear], np.asarray(fast.prim)[clear]
    np.testing.assert_array_equal(fp, pp)
    hit = np.isfinite(pt)
    np.testing.assert_array_equal(np.isfinite(ft), hit)
    length = np.linalg.norm(d[clear][hit], axis=-1)
    np.testing.assert_allclose(ft[hit] * length, pt[hit] * length, rtol=T_RTOL, atol=T_ATOL_SCENE * scale)
    # Shadow queries: t_max on either side of the nearest hit, never within
    # 1 % of it, so the answer is "blocked" exactly when t_max is beyond it.
    rng = np.random.default_rng(seed + 1)
    factor = np.where(rng.uniform(size=N_RAYS) < 0.5, rng.uniform(0.3, 0.99, N_RAYS), rng.uniform(1.01, 2, N_RAYS))
    t_max = np.where(np.isfinite(t_ref), t_ref * factor, scale * 10).astype(np.float32)
    blocked = np.asarray(_occluded["fast", method](scene, o, d, t_max))[clear]
    np.testing.assert_array_equal(blocked, np.asarray(_occluded["plain", method](scene, o, d, t_max))[clear])
    np.testing.assert_array_equal(blocked, np.isfinite(t_ref[clear]) & (factor[clear] > 1))


# --------------------------------------------------------------------------
# Camera rays, programs, whole images
# --------------------------------------------------------------------------


def test_fast_camera_rays_are_the_camera_module_rays():
    c = cam.rotate_yaw(cam.move(cam.make_camera(37, 23), right=0.3, forward=0.2), 0.4)
    pix = jnp.arange(37 * 23, dtype=jnp.int32)
    px, py = cam.pixel_centres(pix, 37)
    np.testing.assert_array_equal(np.asarray(px), np.arange(37 * 23) % 37 + 0.5)
    np.testing.assert_array_equal(np.asarray(py), np.arange(37 * 23) // 37 + 0.5)
    o, d = cam.primary_rays(c, px, py)
    o_ref, d_ref = cam.primary_rays(c, px, py)
    np.testing.assert_array_equal(np.asarray(o), np.asarray(o_ref))
    # Same formula, different rounding order: a few float32 ulps of a unit vector.
    np.testing.assert_allclose(np.asarray(d), np.asarray(d_ref), atol=4e-7)


@pytest.mark.parametrize("width", [1, 3, 500, 32768])
def test_pixel_centres_are_exact_at_row_boundaries(width):
    # The float estimate of the row is off by one just before and after a
    # row boundary, where the integer correction must fix it; the biggest
    # image (32768 x 32768) has ids up to 2**30, beyond float32's 2**24.
    rows = np.unique(np.linspace(0, min(32768, (1 << 30) // width) - 1, 300).astype(np.int64))
    ids = np.concatenate([rows * width, rows * width + width - 1, rows * width + width // 2])
    px, py = jax.jit(cam.pixel_centres, static_argnums=1)(jnp.asarray(ids, jnp.int32), width)
    np.testing.assert_array_equal(np.asarray(px), ids % width + 0.5)
    np.testing.assert_array_equal(np.asarray(py), ids // width + 0.5)


def test_scene_without_spheres_traces_no_sphere_code():
    with_spheres, _, d = _cornell_rays("fig15")
    without, _, _ = _cornell_rays("fig14")
    o = jnp.zeros(3)
    fast = accel.BruteForce("inverse")
    assert "sphere_test" in scopes_of(fast.closest, with_spheres, o, d)
    assert "sphere_test" in scopes_of(fast.occluded, with_spheres, o, d, jnp.ones(d.shape[0]))
    assert "sphere_test" not in scopes_of(fast.closest, without, o, d)
    assert "sphere_test" not in scopes_of(fast.occluded, without, o, d, jnp.ones(d.shape[0]))


def test_make_names_the_method():
    assert accel.make_intersector("fast", "inverse").method == "inverse"
    assert accel.make_intersector("fast", "moller-trumbore").name == "fast"
    with pytest.raises(ValueError, match="method"):
        accel.BruteForce("cramer")


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", ["fig02", "fig13", "fig14", "fig15"])
def test_fast_image_matches_plain_image(name, method):
    p = jaxrt.get_preset(name, 64, 64)
    plain = np.asarray(render(p.scene, p.camera, p.settings.replace(kernel="plain", method=method)))
    fast = np.asarray(render(p.scene, p.camera, p.settings.replace(kernel="fast", method=method)))
    diff = np.abs(fast - plain).max(axis=-1)
    # Away from edges only rounding differs: t up to 4e-6 relative short
    # moves the hit point by about that much, which changes D = P cos/(4 pi r^2)
    # by ~1e-5 relative on colours below 1; 2e-4 is a 3x margin over the
    # largest such difference seen (6e-5).
    # Edge pixels: a ray through a shared edge or a room corner is a tie that
    # the kernels may break differently (a different wall's colour), and a
    # floor point in a corner is lit or shadowed by rounding. None at 64 x 64
    # now, up to 9 (0.22 %) before geometry had accel's edge slack; 0.5 %.
    assert (diff > 2e-4).mean() <= 0.005, f"{(diff > 2e-4).sum()} pixels differ"
    # The typical pixel differs by the packed t alone (median 1e-6 seen);
    # a systematic error (a wrong factor in D, a wrong normal) would be 1e-3+.
    assert np.median(diff) < 1e-5


def test_no_cliff_past_256_primitives():
    """Past 2**MAX_ID_BITS primitives the packed key holds a loop step's places and the
    step's winner moves into a carried id: the same hits as carrying t and the id apart."""
    rng = np.random.default_rng(5)
    centres = rng.uniform(-1, 1, (600, 3))
    tris = centres[:, None] + rng.normal(scale=0.08, size=(600, 3, 3))
    scene = jaxrt.make_scene(triangles=tris, spheres_center=[[0.0, 0.0, 0.5]], spheres_radius=[0.3],
                             materials=[jaxrt.make_material()])
    n = 4096
    o = jnp.asarray(np.tile([0.0, 0.0, -3.0], (n, 1)), jnp.float32)
    d = rng.normal(size=(n, 3)) * [0.3, 0.3, 0.0] + [0.0, 0.0, 1.0]
    d = jnp.asarray(d / np.linalg.norm(d, axis=1, keepdims=True), jnp.float32)
    by_steps = jax.jit(lambda s, o, d: accel.BruteForce().closest(s, o, d))(scene, o, d)
    apart = jax.jit(lambda s, o, d: accel.BruteForce(pack=False).closest(s, o, d))(scene, o, d)
    hit = np.isfinite(np.asarray(apart.t))
    assert 0.3 < hit.mean() < 0.99
    np.testing.assert_array_equal(np.asarray(by_steps.prim), np.asarray(apart.prim))
    # t is short by at most 2**-19 relative (four place bits), never long.
    t0, t1 = np.asarray(apart.t)[hit], np.asarray(by_steps.t)[hit]
    assert (t1 <= t0).all() and ((t0 - t1) <= 2.0**-19 * t0).all()
    # And the reference kernel agrees but for rounding ties at shared edges.
    plain = jax.jit(lambda s, o, d: accel.Reference().closest(s, o, d))(scene, o, d)
    assert (np.asarray(plain.prim) != np.asarray(apart.prim)).mean() < 1e-3
