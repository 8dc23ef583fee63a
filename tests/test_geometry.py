"""Properties of the one-ray intersection functions in ``jaxrt.geometry``.

Each hypothesis example is a batch of ``B`` random cases: the first row comes
from hypothesis itself (so it explores 0, 1 and the other edges of every
parameter and shrinks a failure to something readable), the other rows from
a NumPy generator seeded by hypothesis. Every function is jitted once on
``B``-row inputs, so an example costs one call of a compiled kernel.

Cases are built in float64, rounded once to float32 (jaxrt's precision), and
checked in float64 against those float32 numbers, so the checks see only the
error jaxrt makes, not the rounding of its inputs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

import jaxrt
from jaxrt import geometry
from jaxrt.shading import spawn
from jaxrt.vec import V3

B = 256
#: float32 unit roundoff.
EPS = 2.0**-24

_mt = jax.jit(jax.vmap(geometry.intersect_triangle_moller_trumbore))
_inv = jax.jit(jax.vmap(geometry.intersect_triangle_inverse))
TRIANGLE_TESTS = {"moller-trumbore": _mt, "inverse": _inv}
_sphere = jax.jit(jax.vmap(geometry.intersect_sphere))


_hit_point = jax.jit(lambda o, d, t: o + t[:, None] * d)


@jax.jit
def _spawn_from_hit(o, d, t, n):
    """jaxrt's hit point ``o + t d`` in float32, the normal facing the ray, and the spawned origin."""
    p = o + t[:, None] * d
    n = n / jnp.linalg.norm(n, axis=-1, keepdims=True)
    n = jnp.where((jnp.sum(n * d, -1) > 0)[:, None], -n, n)
    return p, n, spawn(V3.of(p), V3.of(n), t).stack()


def units(k: int):
    """``(B, k)`` numbers in ``[0, 1]``: row 0 drawn by hypothesis, the rest by a seeded generator."""

    def fill(args):
        first, seed = args
        u = np.random.default_rng(seed).random((B, k))
        u[0] = first
        return u

    row = st.lists(st.floats(0.0, 1.0), min_size=k, max_size=k)
    return st.tuples(row, st.integers(0, 2**32 - 1)).map(fill)


def rows(k: int, seed: int = 0) -> np.ndarray:
    """A fixed ``(B, k)`` batch for ``@example``: the extreme scales are always tried."""
    return np.random.default_rng(seed).random((B, k))


def scales():
    """A scene scale ``10**x``, ``x`` in ``[-4, 4]``."""
    return st.floats(-4.0, 4.0).map(lambda x: 10.0**x)


def f32(x) -> np.ndarray:
    return np.asarray(x, np.float32)


def f64(x) -> np.ndarray:
    return np.asarray(x, np.float64)


def lerp(u, lo, hi):
    return lo + (hi - lo) * u


def unit_vectors(u_cos, u_phi) -> np.ndarray:
    """Uniform directions on the sphere from two unit numbers."""
    z = lerp(u_cos, -1.0, 1.0)
    phi = 2 * np.pi * u_phi
    s = np.sqrt(np.maximum(1 - z * z, 0.0))
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], -1)


def frame(n: np.ndarray, u_turn) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents ``t1, t2`` with ``(t1, t2, n)`` orthonormal, turned by ``2 pi u_turn`` about ``n``."""
    helper = np.where((np.abs(n[:, 0]) < 0.6)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    a = np.cross(n, helper)
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b = np.cross(n, a)
    ang = 2 * np.pi * u_turn[:, None]
    return np.cos(ang) * a + np.sin(ang) * b, -np.sin(ang) * a + np.cos(ang) * b


def triangles(u: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Well-shaped triangles from ``u[:, :9]``: ``(B, 3, 3)`` float32 vertices and their float64 unit normals.

    Edges are ``0.3..1`` times ``scale`` with the angle between them in
    ``30..150`` degrees, so no triangle is a sliver; ``v0`` is anywhere in a
    box of half-size ``scale``.
    """
    n = unit_vectors(u[:, 0], u[:, 1])
    t1, t2 = frame(n, u[:, 2])
    a = lerp(u[:, 3], 0.3, 1.0)[:, None] * scale
    b = lerp(u[:, 4], 0.3, 1.0)[:, None] * scale
    phi = np.radians(lerp(u[:, 5], 30.0, 150.0))[:, None]
    v0 = lerp(u[:, 6:9], -1.0, 1.0) * scale
    v1 = v0 + a * t1
    v2 = v0 + b * (np.cos(phi) * t1 + np.sin(phi) * t2)
    v = f32(np.stack([v0, v1, v2], 1))
    nv = np.cross(f64(v[:, 1]) - v[:, 0], f64(v[:, 2]) - v[:, 0])
    return v, nv / np.linalg.norm(nv, axis=-1, keepdims=True)


def barycentric(v: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Float64 barycentrics ``(u, v)`` of points ``p`` projected on each triangle's plane."""
    v = f64(v)
    e1, e2, w = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0], p - v[:, 0]
    d11, d12, d22 = (e1 * e1).sum(-1), (e1 * e2).sum(-1), (e2 * e2).sum(-1)
    w1, w2 = (w * e1).sum(-1), (w * e2).sum(-1)
    den = d11 * d22 - d12 * d12
    return (d22 * w1 - d12 * w2) / den, (d11 * w2 - d12 * w1) / den


def rays_at(v, normal, u, scale: float, bary_lo: float = 0.0, bary_hi: float = 1.0, *, inside: bool = False):
    """Rays from ``u[:, :7]`` aimed at the point of barycentrics in ``[bary_lo, bary_hi]^2`` of each plane.

    The ray makes an angle of at most ``84`` degrees with the normal
    (``|cos| >= 0.1``, from either side), its origin is ``0.5..2 scale`` from
    the target, and ``|d|`` is ``0.5..2`` (t is in units of ``|d|``).
    ``inside=True`` folds the square onto the triangle (``u + v <= 1``).
    Returns float32 ``o, d``, the float64 barycentrics ``(bu, bv)`` where the
    float32 ray crosses the plane, and the ``t`` of that crossing.
    """
    bu, bv = lerp(u[:, 0], bary_lo, bary_hi), lerp(u[:, 1], bary_lo, bary_hi)
    if inside:
        fold = bu + bv > 1
        bu, bv = np.where(fold, 1 - bu, bu), np.where(fold, 1 - bv, bv)
    vf = f64(v)
    target = vf[:, 0] + bu[:, None] * (vf[:, 1] - vf[:, 0]) + bv[:, None] * (vf[:, 2] - vf[:, 0])
    cos = lerp(u[:, 2], 0.1, 1.0) * np.where(u[:, 3] < 0.5, -1.0, 1.0)
    t1, _ = frame(normal, u[:, 4])
    direction = cos[:, None] * normal + np.sqrt(1 - cos**2)[:, None] * t1
    length = lerp(u[:, 5], 0.5, 2.0)[:, None]
    dist = lerp(u[:, 6], 0.5, 2.0)[:, None] * scale
    o = f32(target - dist * direction)
    d = f32(direction * length)
    # Barycentrics where the float32 ray actually crosses the plane.
    of, df = f64(o), f64(d)
    t_plane = ((vf[:, 0] - of) * normal).sum(-1) / (df * normal).sum(-1)
    bu, bv = barycentric(v, of + t_plane[:, None] * df)
    return o, d, bu, bv, t_plane


def _call(fn, *args):
    return tuple(np.asarray(x, np.float64) for x in fn(*(jnp.asarray(a) for a in args)))


# --------------------------------------------------------------------------
# Triangles
# --------------------------------------------------------------------------

#: Float32 error of the barycentrics u, v. Both methods compute them from
#: o - v0 and the edges, so the error is about eps * |o - v0| / edge (<= ~10
#: for these rays) / sin(angle between edges) (<= 2) / |cos| (<= 10), i.e.
#: ~1e-5 at worst; measured up to 4.5e-6.
BARY_TOL = 5e-5
#: Relative float32 error of t: a few ulps amplified by 1/|cos| <= 10 and
#: the same conditioning; measured up to 9e-7.
T_RTOL = 1e-5
#: Rays are compared between the two methods only when the point where they
#: cross the plane is this far (in barycentric units) from every edge line:
#: 20 x BARY_TOL, so inside or outside is decided by the geometry, never by
#: rounding. Nearer an edge either answer is right.
EDGE_MARGIN = 1e-3
#: Distance of a hit point from the plane, relative to |o - v0| + t |d| (the
#: size of the numbers the solve works with): a few float32 roundings of
#: those; measured up to 2.1 eps.
PLANE_RTOL = 16 * EPS


def _hit(t):
    return np.isfinite(t), np.where(np.isfinite(t), t, 0.0)


@settings(max_examples=100)
@given(units(9), units(7), scales())
@example(rows(9, seed=1), rows(7, seed=2), 1e-4)
@example(rows(9, seed=1), rows(7, seed=2), 1e4)
def test_moller_trumbore_and_inverse_agree_away_from_edges(ut, ur, scale):
    v, normal = triangles(ut, scale)
    o, d, bu, bv, t_plane = rays_at(v, normal, ur, scale, -0.5, 1.5)
    clear = np.minimum(np.minimum(np.abs(bu), np.abs(bv)), np.abs(1 - bu - bv)) >= EDGE_MARGIN
    assert clear.sum() >= B // 2  # the margin removes a thin band, not the test
    inside = (bu > 0) & (bv > 0) & (bu + bv < 1)
    want = clear & inside
    mt = _call(_mt, o, d, v[:, 0], v[:, 1], v[:, 2])
    inv = _call(_inv, o, d, v[:, 0], v[:, 1], v[:, 2])
    for name, (t, u, w) in (("moller-trumbore", mt), ("inverse", inv)):
        # Hit or miss as the exact geometry says, and the float64 (t, u, v).
        assert np.array_equal(np.isfinite(t)[clear], inside[clear]), name
        np.testing.assert_allclose(t[want], t_plane[want], rtol=T_RTOL, err_msg=name)
        np.testing.assert_allclose(u[want], bu[want], rtol=0, atol=BARY_TOL, err_msg=name)
        np.testing.assert_allclose(w[want], bv[want], rtol=0, atol=BARY_TOL, err_msg=name)
        # A miss reports u = v = 0, not garbage.
        assert np.all(u[~np.isfinite(t)] == 0) and np.all(w[~np.isfinite(t)] == 0), name
    # Hence the two agree with each other within twice those bounds.
    np.testing.assert_allclose(mt[0][want], inv[0][want], rtol=2 * T_RTOL)
    np.testing.assert_allclose(mt[1][want], inv[1][want], rtol=0, atol=2 * BARY_TOL)
    np.testing.assert_allclose(mt[2][want], inv[2][want], rtol=0, atol=2 * BARY_TOL)


@settings(max_examples=100)
@given(units(9), units(7), scales())
def test_triangle_hits_lie_on_the_plane_and_inside(ut, ur, scale):
    """Every hit, edges included: on the plane, inside up to rounding, with its own (u, v)."""
    v, normal = triangles(ut, scale)
    o, d, *_ = rays_at(v, normal, ur, scale, -0.2, 1.2)
    for name, fn in TRIANGLE_TESTS.items():
        t, u, w = _call(fn, o, d, v[:, 0], v[:, 1], v[:, 2])
        hit, t = _hit(t)
        assert hit.sum() >= B // 8, name  # a quarter of the aim points are inside
        p = f64(o) + t[:, None] * f64(d)
        size = np.linalg.norm(f64(o) - v[:, 0], axis=-1) + t * np.linalg.norm(f64(d), axis=-1)
        plane = np.abs(((p - v[:, 0]) * normal).sum(-1))
        assert np.all(plane[hit] <= PLANE_RTOL * size[hit]), (name, (plane / size)[hit].max() / EPS)
        bu, bv = barycentric(v, p)
        bu, bv, u, w = bu[hit], bv[hit], u[hit], w[hit]
        assert np.all(bu >= -BARY_TOL) and np.all(bv >= -BARY_TOL) and np.all(bu + bv <= 1 + BARY_TOL), name
        np.testing.assert_allclose(u, bu, rtol=0, atol=BARY_TOL, err_msg=name)
        np.testing.assert_allclose(w, bv, rtol=0, atol=BARY_TOL, err_msg=name)


@settings(max_examples=100)
@given(units(9), units(9), scales())
@example(rows(9, seed=1), rows(9, seed=2), 1e-4)
@example(rows(9, seed=1), rows(9, seed=2), 1e4)
def test_ray_leaving_a_triangle_does_not_hit_it_again(ut, ur, scale):
    """A secondary ray from ``spawn`` going away from the surface misses the surface it left."""
    v, normal = triangles(ut, scale)
    o, d, *_ = rays_at(v, normal, ur, scale, inside=True)
    for name, fn in TRIANGLE_TESTS.items():
        t = np.asarray(fn(o, d, v[:, 0], v[:, 1], v[:, 2]).t)
        hit = np.isfinite(t)
        assert hit.sum() >= B * 3 // 4, name  # all aimed inside; a few land on an edge
        t = np.where(hit, t, 1.0).astype(np.float32)
        _, n, origin = _spawn_from_hit(o, d, t, f32(normal))
        n = f64(n)
        # Any direction on the side the normal faces, down to 0.1 degree
        # from grazing.
        cos = lerp(ur[:, 7], 2e-3, 1.0)[:, None]
        t1, _ = frame(n, ur[:, 8])
        out = f32(cos * n + np.sqrt(1 - cos**2) * t1)
        again = np.asarray(fn(origin, out, v[:, 0], v[:, 1], v[:, 2]).t)
        assert np.all(np.isinf(again[hit])), (name, scale, again[hit][np.isfinite(again[hit])][:3])


@settings(max_examples=100)
@given(units(10), st.integers(0, 2), scales())
def test_rays_parallel_to_a_triangle_give_no_nan(u, axis, scale):
    """In the triangle's plane and off it: a miss (``t = inf``), never NaN."""
    # Triangles in a plane ``x[axis] = level`` and directions with
    # ``d[axis] = 0``, so "parallel" is exact in float32 (det = 0 exactly).
    pts = lerp(u[:, :6], -1.0, 1.0).reshape(B, 3, 2) * scale
    level = lerp(u[:, 6], -1.0, 1.0)[:, None] * scale
    v = f32(np.insert(pts, axis, np.broadcast_to(level, (B, 3)), axis=2))
    angle = 2 * np.pi * u[:, 7]
    d = f32(np.insert(np.stack([np.cos(angle), np.sin(angle)], -1), axis, 0.0, axis=1))
    start = np.insert(lerp(u[:, 8:10], -1.0, 1.0) * scale, axis, level[:, 0], axis=1)
    lift = np.zeros((B, 3))
    lift[:, axis] = lerp(u[:, 0], 0.1, 1.0) * scale
    for name, fn in TRIANGLE_TESTS.items():
        for o in (f32(start), f32(start + lift), f32(start - lift)):
            t, uu, vv = (np.asarray(x) for x in fn(o, d, v[:, 0], v[:, 1], v[:, 2]))
            assert not (np.isnan(t).any() or np.isnan(uu).any() or np.isnan(vv).any()), name
            assert np.all(np.isinf(t)), name


def test_tilted_ray_in_a_triangle_plane_gives_no_nan():
    """Nearly parallel, in a tilted plane where float32 cannot make it exact."""
    rng = np.random.default_rng(7)
    n = unit_vectors(rng.random(B), rng.random(B))
    t1, t2 = frame(n, rng.random(B))
    v = f32(np.stack([np.zeros((B, 3)), t1, t1 * 0.3 + t2], 1) + rng.normal(size=(B, 1, 3)))
    o = f32(f64(v[:, 0]) + 0.2 * t1 + 0.3 * t2)  # in the plane, inside the triangle
    d = f32(t1 * rng.normal(size=(B, 1)) + t2 * rng.normal(size=(B, 1)))
    for name, fn in TRIANGLE_TESTS.items():
        for lift in (0.0, 0.5):
            t, uu, vv = (np.asarray(x) for x in fn(f32(o + lift * n), d, v[:, 0], v[:, 1], v[:, 2]))
            assert not (np.isnan(t).any() or np.isnan(uu).any() or np.isnan(vv).any()), name
            if lift:
                assert np.all(np.isinf(t)), name  # off the plane, parallel: nothing to hit


# --------------------------------------------------------------------------
# Spheres
# --------------------------------------------------------------------------


def spheres(u: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """From ``u[:, :4]``: float32 centres in a box of half-size ``scale``, radii ``0.1..1 scale``."""
    c = lerp(u[:, :3], -1.0, 1.0) * scale
    r = lerp(u[:, 3], 0.1, 1.0) * scale
    return f32(c), f32(r)


def rays_to_sphere(c, r, u, distance_lo, distance_hi, reach=0.99):
    """From ``u[:, :6]``: rays that hit each sphere, ``|d|`` in ``0.5..2``.

    Origins are ``distance_lo..distance_hi`` radii from the centre. From
    outside (``distance_lo > 1``) a ray is aimed at a point within ``reach``
    radii of the centre, across the line of sight; from inside, any
    direction hits.
    """
    cf, rf = f64(c), f64(r)[:, None]
    w = unit_vectors(u[:, 0], u[:, 1])
    o = cf + lerp(u[:, 2], distance_lo, distance_hi)[:, None] * rf * w
    if distance_lo > 1:
        t1, _ = frame(w, u[:, 3])
        d = cf + (reach * u[:, 4])[:, None] * rf * t1 - o
    else:
        d = unit_vectors(u[:, 3], u[:, 4])
    d *= (lerp(u[:, 5], 0.5, 2.0) / np.linalg.norm(d, axis=-1))[:, None]
    return f32(o), f32(d)


def radial_error(o, d, t, c, r):
    """``| |o + t d - c| - r |`` in float64 for the float32 inputs and result (``t = inf`` reads as 0)."""
    p = f64(o) + np.where(np.isfinite(t), f64(t), 0.0)[:, None] * f64(d)
    return np.abs(np.linalg.norm(p - f64(c), axis=-1) - f64(r))


#: Radial error of a sphere hit, relative to |o - c| + r. Every quantity in
#: the stable test is built from oc = o - c, |d| and r without cancelling
#: large terms, so the error is a few float32 roundings of |o - c| and r (t
#: error grows near grazing, but along the tangent, where it moves the point
#: off the surface only to second order). Measured up to 4.3 eps.
SPHERE_RTOL = 32 * EPS


@settings(max_examples=100)
@given(units(4), units(6), scales())
def test_sphere_hits_lie_on_the_sphere(us, ur, scale):
    c, r = spheres(us, scale)
    # From outside (1.05..20 radii) and from inside (0..0.95 radii).
    for lo, hi in ((1.05, 20.0), (0.0, 0.95)):
        o, d = rays_to_sphere(c, r, ur, lo, hi)
        t = np.asarray(_sphere(o, d, c, r))
        assert np.all(np.isfinite(t)), (lo, hi)  # every ray was aimed at the sphere
        assert np.all(t > 0)
        size = np.linalg.norm(f64(o) - f64(c), axis=-1) + f64(r)
        err = radial_error(o, d, t, c, r) / size
        assert err.max() <= SPHERE_RTOL, (lo, hi, err.max() / EPS)


@settings(max_examples=100)
@given(units(4), units(8), scales())
@example(rows(4, seed=1), rows(8, seed=2), 1e-4)
@example(rows(4, seed=1), rows(8, seed=2), 1e4)
def test_ray_leaving_a_sphere_does_not_hit_it_again(us, ur, scale):
    """From a camera 1.5..10 radii out, spawn off the hit point, leave on the outside: no hit."""
    c, r = spheres(us, scale)
    o, d = rays_to_sphere(c, r, ur, 1.5, 10.0)
    t = np.asarray(_sphere(o, d, c, r))
    assert np.all(np.isfinite(t))
    p = np.asarray(_hit_point(o, d, t))
    normal = (p - c) / r[:, None]  # eq. 6, as jaxrt's surface record, in float32
    _, n, origin = _spawn_from_hit(o, d, t, f32(normal))
    n = f64(n)
    # Any direction on the outside, down to 0.1 degree from grazing.
    cos = lerp(ur[:, 6], 2e-3, 1.0)[:, None]
    t1, _ = frame(n, ur[:, 7])
    out = f32(cos * n + np.sqrt(1 - cos**2) * t1)
    again = np.asarray(_sphere(origin, out, c, r))
    assert np.all(np.isinf(again)), (scale, again[np.isfinite(again)][:3])


#: A ray that starts on the sphere (up to float32 rounding) and leaves along
#: the tangent is the one degenerate case: |o - c|^2 - r^2 is then rounding
#: noise of a few eps r^2, so the solver may return a hit anywhere the ray is
#: that close to the surface, up to ~sqrt(noise) r along it, which is a
#: radial error of ~noise r. Measured: t <= 16 sqrt(eps) r / |d|, radial error
#: <= 64 eps (|o - c| + r). The bounds allow 4x and 16x that.
ON_SURFACE_T = 64 * np.sqrt(EPS)
ON_SURFACE_RTOL = 1024 * EPS


@settings(max_examples=100)
@given(units(7), scales())
def test_rays_tangent_to_a_sphere_give_no_nan(u, scale):
    """Tangent rays, from 0.5 or 3 radii before the tangent point and from the
    point itself: ``inf`` or a point on the sphere, never NaN."""
    c, r = spheres(u, scale)
    w = unit_vectors(u[:, 4], u[:, 5])
    t1, _ = frame(w, u[:, 6])
    touch = f64(c) + f64(r)[:, None] * w
    d = f32(t1)
    for back, rtol in ((0.5, SPHERE_RTOL), (3.0, SPHERE_RTOL), (0.0, ON_SURFACE_RTOL)):
        o = f32(touch - back * f64(r)[:, None] * t1)
        t = np.asarray(_sphere(o, d, c, r))
        assert not np.isnan(t).any(), back
        hit = np.isfinite(t)
        size = np.linalg.norm(f64(o) - f64(c), axis=-1) + f64(r)
        err = np.where(hit, radial_error(o, d, t, c, r) / size, 0.0)
        i = int(np.argmax(err))
        assert err[i] <= rtol, (back, err[i] / EPS, o[i], d[i], c[i], r[i], t[i])
        if back == 0.0:
            assert np.all(np.where(hit, t, 0.0) <= ON_SURFACE_T * r), back


def naive_sphere_t(o, d, c, r) -> np.ndarray:
    """The report's §5 quadratic, literally, in float32 (NumPy), for comparison."""
    o, d, c, r = f32(o), f32(d), f32(c), f32(r)
    with np.errstate(invalid="ignore"):
        a = np.sum(d * d, -1)
        b = np.float32(2) * np.sum(d * (o - c), -1)
        cc = np.sum(c * c, -1) + np.sum(o * o, -1) - np.float32(2) * np.sum(c * o, -1) - r * r
        disc = b * b - np.float32(4) * a * cc
        t = (-b - np.sqrt(disc)) / (np.float32(2) * a)
    return np.where(disc >= 0, t, np.inf)


#: How far the far-away camera sits, in radii.
FAR = 1e4


@settings(max_examples=100)
@given(units(4), units(6), st.floats(-2.0, 2.0).map(lambda x: 10.0**x))
def test_far_away_origins_still_hit_the_sphere_accurately(us, ur, scale):
    """Camera 1e4 radii away: the stable test hits every ray, within a few ulps of
    the distance; the report's naive quadratic, in the same float32, does not.

    b^2 and 4ac are then ~1e8 r^2 apart by ~r^2: float32 keeps 7 digits, so
    the naive discriminant is rounding noise, and it misses or lands off the
    sphere on nearly every ray. (Scales 1e-2..1e2 keep r^2 * 1e8 in
    float32 range for the naive formula; the stable one is scale-free.)
    """
    c, r = spheres(us, scale)
    o, d = rays_to_sphere(c, r, ur, FAR, FAR, reach=0.9)
    t = np.asarray(_sphere(o, d, c, r))
    assert np.all(np.isfinite(t))
    size = np.linalg.norm(f64(o) - f64(c), axis=-1) + f64(r)
    err = radial_error(o, d, t, c, r)
    assert np.all(err / size <= SPHERE_RTOL), (err / size).max() / EPS
    # Relative to the sphere, that is FAR * 32 eps ~ 2 % of the radius at
    # worst, and typically far less.
    assert np.median(err / f64(r)) <= 2e-3
    # The naive form misses, or lands more than 10 % of a radius off, on
    # nearly all of the same rays (measured: over 99 % of every batch).
    tn = naive_sphere_t(o, d, c, r)
    bad = ~np.isfinite(tn) | (radial_error(o, d, tn, c, r) > 0.1 * f64(r))
    assert bad.mean() >= 0.9, bad.mean()


# --------------------------------------------------------------------------
# Closest hit over a scene
# --------------------------------------------------------------------------


def _small_scene():
    """One triangle at z = 2 and one sphere at z = 4, both in front of the origin."""
    return jaxrt.make_scene(
        triangles=[[[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]]],
        spheres_center=[[0.0, 0.0, 4.0]],
        spheres_radius=[0.5],
        spheres_material=np.array([0]),
        materials=[jaxrt.make_material()],
    )


_closest = jax.jit(jax.vmap(lambda s, o, d: geometry.closest_hit(s, o, d), in_axes=(None, 0, 0)))
_any = jax.jit(jax.vmap(lambda s, o, d, m: geometry.any_hit(s, o, d, m), in_axes=(None, 0, 0, 0)))


@settings(max_examples=100)
@given(units(2))
def test_closest_hit_misses_are_prim_minus_one_at_infinity(u):
    scene = _small_scene()
    third = B // 3
    # Rays into the half-space z < 0, away from both primitives: misses ...
    away = unit_vectors(lerp(u[:, 0], -1.0, -0.05), u[:, 1])
    # ... rays from the origin along +z, which cross the triangle (prim 0)
    # at t = 2 before the sphere ...
    ahead = np.tile([0.0, 0.0, 1.0], (B, 1))
    # ... and from z = 3, past the triangle, which hit the sphere (prim 1) at t = 0.5.
    o = np.zeros((B, 3), np.float32)
    o[2 * third :, 2] = 3.0
    d = f32(np.concatenate([away[:third], ahead[third:]]))
    t, prim = (np.asarray(x) for x in _closest(scene, o, d))
    assert np.all(prim[:third] == -1) and np.all(t[:third] == np.inf)
    assert not np.asarray(_any(scene, o, d, np.full(B, np.inf, np.float32)))[:third].any()
    assert np.all(prim[third : 2 * third] == 0)
    np.testing.assert_allclose(t[third : 2 * third], 2.0, rtol=1e-6)
    assert np.all(prim[2 * third :] == 1)
    np.testing.assert_allclose(t[2 * third :], 0.5, rtol=1e-6)
