"""optics.py: reflection, refraction and Fresnel as properties over random inputs.

Each property runs thousands of examples against one jitted batch function,
so there is one compile per function, not one per example.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from jaxrt import optics
from jaxrt.vec import V3

BATCH = 64
F32 = np.finfo(np.float32).eps  # 1.19e-7

unit_components = arrays(np.float64, (BATCH, 3), elements=st.floats(-1, 1, allow_nan=False, width=64))
etas = st.sampled_from([1 / 1.52, 1.52, 1 / 1.33, 1.33, 1.0, 2.4, 1 / 2.4])


def _unit(a):
    a = np.asarray(a, np.float64)
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    a = np.where(n < 1e-3, [0.0, 0.0, 1.0], a)
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _facing(d, n):
    """Make each normal face against its direction (optics' convention)."""
    flip = np.sum(d * n, -1, keepdims=True) > 0
    return np.where(flip, -n, n)


# optics works on V3 (three component arrays); these take and give (..., 3) arrays.
reflect = jax.jit(lambda d, n: optics.reflect(V3.of(d), V3.of(n)).stack())


@jax.jit
def refract(d, n, eta):
    t, tir = optics.refract(V3.of(d), V3.of(n), eta)
    return t.stack(), tir


def orient(d, n, ior):
    return optics.orient(V3.of(d), V3.of(n), ior)
fresnel = jax.jit(optics.fresnel_dielectric)
schlick = jax.jit(optics.fresnel_schlick)


def f32(a):
    return jnp.asarray(a, jnp.float32)


@settings(max_examples=60)  # 60 batches x 64 = 3840 rays
@given(unit_components, unit_components)
def test_reflection_keeps_length_and_angle_and_is_an_involution(d, n):
    d, n = _unit(d), _unit(n)
    r = np.asarray(reflect(f32(d), f32(n)), np.float64)
    # float32 arithmetic on unit vectors: a few ulps
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), 1.0, atol=8 * F32)
    np.testing.assert_allclose(np.sum(r * n, -1), -np.sum(d * n, -1), atol=8 * F32)
    back = np.asarray(reflect(f32(r), f32(n)))
    np.testing.assert_allclose(back, d, atol=16 * F32)


@settings(max_examples=60)
@given(unit_components, unit_components, etas)
def test_refraction_obeys_snell_and_stays_in_the_plane(d, n, eta):
    d, n = _unit(d), _unit(n)
    n = _facing(d, n)
    t, tir = refract(f32(d), f32(n), jnp.full((BATCH,), eta, jnp.float32))
    t, tir = np.asarray(t, np.float64), np.asarray(tir)
    cos_i = -np.sum(d * n, -1)
    sin_i = np.sqrt(np.maximum(0, 1 - cos_i**2))
    np.testing.assert_allclose(np.linalg.norm(t, axis=-1), 1.0, atol=16 * F32)
    # Total internal reflection exactly when eta sin_i > 1 (away from the
    # critical angle itself by a float32 margin).
    margin = np.abs(eta * sin_i - 1) > 1e-5
    np.testing.assert_array_equal(tir[margin], (eta * sin_i > 1)[margin])
    ok = ~tir & margin
    sin_t = np.linalg.norm(np.cross(t, n), axis=-1)
    # eta1 sin1 = eta2 sin2, i.e. sin_t = eta sin_i: float32 accuracy
    np.testing.assert_allclose(sin_t[ok], (eta * sin_i)[ok], atol=64 * F32)
    # In the plane of incidence: t . (d x n) = 0.
    plane = np.cross(d, n)
    np.testing.assert_allclose(np.sum(t * plane, -1)[ok], 0.0, atol=64 * F32)
    # The transmitted ray continues to the far side.
    assert (np.sum(t * n, -1)[ok] <= 1e-6).all()


@settings(max_examples=60)
@given(unit_components, unit_components, etas)
def test_refracting_back_returns_the_original_direction(d, n, eta):
    d, n = _unit(d), _unit(n)
    n = _facing(d, n)
    t, tir = refract(f32(d), f32(n), jnp.full((BATCH,), eta, jnp.float32))
    # Light paths are reversible: a ray coming back along -t from the far
    # side leaves along -d.
    back, _ = refract(-t, f32(-n), jnp.full((BATCH,), 1 / eta, jnp.float32))
    back, tir = np.asarray(back, np.float64), np.asarray(tir)
    cos_i = -np.sum(d * n, -1)
    # Away from grazing and from the critical angle, where the map is
    # ill-conditioned (d(theta_t)/d(theta_i) blows up): 1e-3 keeps cond < ~1e3.
    k = 1 - eta**2 * (1 - cos_i**2)
    ok = ~tir & (k > 1e-3) & (cos_i > 1e-3)
    np.testing.assert_allclose(back[ok], -d[ok], atol=2e-4)


def test_total_internal_reflection_starts_at_the_critical_angle():
    eta = 1.52  # glass to air
    critical = np.arcsin(1 / eta)
    angles = np.array([critical - 1e-4, critical + 1e-4])
    d = np.stack([np.sin(angles), np.zeros(2), np.cos(angles)], -1)
    n = np.array([[0.0, 0.0, -1.0]] * 2)
    _, tir = refract(f32(d), f32(n), jnp.full((2,), eta, jnp.float32))
    assert list(np.asarray(tir)) == [False, True]
    r = fresnel(f32(np.cos(angles)), jnp.full((2,), eta, jnp.float32)).r
    assert float(r[1]) == 1.0 and float(r[0]) < 1.0


def test_fresnel_at_normal_incidence_brewster_and_grazing():
    for n1, n2 in ((1.0, 1.52), (1.52, 1.0), (1.0, 1.33)):
        eta = jnp.float32(n1 / n2)
        r0 = ((n1 - n2) / (n1 + n2)) ** 2
        np.testing.assert_allclose(float(fresnel(jnp.float32(1.0), eta).r), r0, rtol=1e-5)
        np.testing.assert_allclose(float(schlick(jnp.float32(1.0), eta)), r0, rtol=1e-5)
        brewster = np.arctan(n2 / n1)
        rp = float(fresnel(jnp.float32(np.cos(brewster)), eta).rp)
        assert rp < 1e-6, rp  # zero p-polarised reflectance, to float32 rounding
        # Grazing: R -> 1 (continuously: 1e-4 away already above 0.99).
        assert float(fresnel(jnp.float32(0.0), eta).r) == 1.0
        assert float(fresnel(jnp.float32(1e-4), eta).r) > 0.99


@settings(max_examples=40)
@given(arrays(np.float64, BATCH, elements=st.floats(0, 1)), etas)
def test_fresnel_is_a_probability_and_schlick_is_close(cos_i, eta):
    e = jnp.full((BATCH,), eta, jnp.float32)
    f = fresnel(f32(cos_i), e)
    for r in (f.r, f.rs, f.rp, schlick(f32(cos_i), e)):
        r = np.asarray(r)
        assert np.isfinite(r).all() and (r >= 0).all() and (r <= 1).all()
    # Schlick is an approximation, fit for glass and water: within 0.1 of the
    # exact value there (its worst case is near the critical angle). It is
    # not meant for index-matched (eta = 1: it still reflects (1 - cos)^5) or
    # very dense media, so those are not compared.
    if eta in (1.52, 1 / 1.52, 1.33, 1 / 1.33):
        assert np.abs(np.asarray(schlick(f32(cos_i), e)) - np.asarray(f.r)).max() < 0.1


def test_no_nan_for_any_unit_input_including_directions_in_the_surface():
    n = np.array([[0.0, 0.0, -1.0]] * 4)
    d = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
    for eta in (1 / 1.52, 1.52, 1.0):
        e = jnp.full((4,), eta, jnp.float32)
        t, _ = refract(f32(d), f32(n), e)
        outputs = [reflect(f32(d), f32(n)), t, *fresnel(f32(np.zeros(4)), e), schlick(f32(np.zeros(4)), e)]
        ori = orient(f32(d), f32(n), jnp.full((4,), 1.52))
        outputs += [ori.normal.stack(), ori.cos_i, ori.eta]
        for out in outputs:
            assert np.isfinite(np.asarray(out)).all()


def test_orient_flips_the_normal_inside_the_medium():
    d = f32([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    n_out = f32([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])  # outward normal facing -z
    o = orient(d, n_out, jnp.float32(1.52))
    assert list(np.asarray(o.entering)) == [True, False]
    np.testing.assert_allclose(np.asarray(o.normal.stack()), [[0, 0, -1], [0, 0, 1]])
    np.testing.assert_allclose(np.asarray(o.eta), [1 / 1.52, 1.52], rtol=1e-6)


def test_optics_work_on_any_batch_shape():
    d = jnp.ones((2, 5, 3)) / np.sqrt(3)
    n = jnp.broadcast_to(jnp.asarray([0.0, 0.0, -1.0]), (2, 5, 3))
    assert reflect(d, n).shape == (2, 5, 3)
    t, tir = refract(d, n, jnp.full((2, 5), 0.66))
    assert t.shape == (2, 5, 3) and tir.shape == (2, 5)
    assert optics.fresnel_dielectric(jnp.ones((2, 5)), 0.66).r.shape == (2, 5)


def test_no_boundary_reflects_nothing_even_at_grazing_incidence():
    """eta = 1 is no boundary at all: R = 0 and the ray goes straight on, up to grazing.
    (In float32 ``1 - cos^2`` rounds to 1 below cos = 1.7e-4, which made such a ray
    totally reflected, R = 1; hypothesis found it at 20 000 examples.)"""
    cos = np.array([1e-7, 1e-5, 1.6e-4, 1.8e-4, 0.01, 0.5, 1.0])
    one = jnp.ones(len(cos), jnp.float32)
    f = fresnel(f32(cos), one)
    assert np.asarray(f.r).max() == 0.0
    assert (np.asarray(optics.cos2_transmitted(f32(cos), one)) > 0).all()
    sin = np.sqrt(1 - cos**2)
    d = np.stack([sin, np.zeros_like(sin), cos], -1)
    t, tir = refract(f32(d), f32(np.tile([0.0, 0.0, -1.0], (len(cos), 1))), one)
    assert not np.asarray(tir).any()
    np.testing.assert_allclose(np.asarray(t), d, atol=4 * F32)


def _fresnel64(cos_i, eta):
    """Exact Fresnel reflectance in float64 (NumPy arrays) and ``k = cos_t^2``."""
    cos_i = np.asarray(cos_i, np.float64)
    k = 1 - eta**2 * (1 - cos_i**2)
    ct = np.sqrt(np.maximum(k, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        rs = np.where(eta * cos_i + ct > 0, ((eta * cos_i - ct) / (eta * cos_i + ct)) ** 2, 1.0)
        rp = np.where(cos_i + eta * ct > 0, ((cos_i - eta * ct) / (cos_i + eta * ct)) ** 2, 1.0)
    return np.where(k <= 0, 1.0, 0.5 * (rs + rp)), k


@pytest.mark.slow
@settings(max_examples=100, deadline=None)
@given(arrays(np.float32, 200, elements=st.floats(0, 1, width=32)), etas)
def test_fresnel_agrees_with_float64_at_any_angle(cos_i, eta):
    """Deep run (100 batches of 200 angles: the 20 000 angles of the search that found
    the eta = 1 case, without 20 000 dispatches): float32 Fresnel within 1e-3 of float64
    (the same float32 inputs), except within rounding of the critical angle, where R
    jumps from below 1 to 1 (cos_t = sqrt(k) has an infinite slope at k = 0: |k| < 1e-5
    is skipped)."""
    e = np.float32(eta)
    truth, k = _fresnel64(cos_i, float(e))
    r = np.asarray(fresnel(jnp.asarray(cos_i), jnp.full(cos_i.shape, e)).r, np.float64)
    bad = (np.abs(k) >= 1e-5) & ~(np.abs(r - truth) < 1e-3)
    assert not bad.any(), (cos_i[bad][:5], eta, r[bad][:5], truth[bad][:5])
