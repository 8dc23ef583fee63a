"""Normal maps (jaxrt.textures): a flat map changes nothing; bent normals never leak or go black."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings, strategies as st

import jaxrt
from jaxrt import optics
from jaxrt import textures as T
from jaxrt.shading import irradiance_factor
from jaxrt.vec import V3, dot


def test_a_flat_normal_map_leaves_the_image_identical():
    """Waves of amplitude 0 are a flat map: tangent-space (0, 0, 1) is the geometric normal bit for bit and the
    bending rule does not fire (test below), so the frame is the same; the same program with amplitudes differs."""
    p = jaxrt.get_preset("cornell", 16, 16)
    base = np.asarray(jaxrt.render(p.scene, p.camera, p.settings))
    rows = range(p.scene.materials.count)
    render = jax.jit(lambda w: jaxrt.render(T.with_textures(p.scene, {(r, T.NORMAL): w for r in rows}),
                                            p.camera, p.settings))
    waves = T.gerstner_waves([(1.0, 0.0), (0.3, 1.0)], [0.3, 0.17], [0.01, 0.005], time=0.4)
    flat = waves.__class__(**{**waves.__dict__, "amplitudes": jnp.zeros(2)})
    # same formulas, but another compiled program: XLA fuses (and contracts to FMA) the shading a little
    # differently, so a value may round 1 ulp apart (measured: <= 1.2e-7 absolute on values <= 1); 2.5e-7 is 2 ulps
    np.testing.assert_allclose(np.asarray(render(flat)), base, rtol=0, atol=2.5e-7)
    wavy = np.asarray(render(waves))
    assert np.all(np.isfinite(wavy)) and wavy.min() >= 0.0
    assert np.abs(wavy - base).max() > 1e-3  # the waves do change the shading


def test_a_flat_normal_image_decodes_to_the_geometric_normal():
    tex = T.image_texture(np.full((2, 3, 3), (0.5, 0.5, 1.0)))
    a, b, c = (2.0 * x - 1.0 for x in T.evaluate(tex, jnp.asarray([0.1, 0.7]), jnp.asarray([0.3, 0.9])))
    # 0.5 is exact in binary and the bilinear weights of a constant sum to 1 within an ulp: |a|, |b| <= 1.2e-7
    assert float(jnp.max(jnp.abs(a))) <= 1.2e-7 and float(jnp.max(jnp.abs(b))) <= 1.2e-7
    np.testing.assert_allclose(np.asarray(c), 1.0, atol=1.2e-7)


def test_the_bending_rule_leaves_an_unperturbed_normal_bit_for_bit():
    rng = np.random.default_rng(1)
    n = 1000
    elevation = np.geomspace(1e-6, 1.0, n)  # down to 1e-6 from grazing
    az = rng.uniform(0, 2 * np.pi, n)
    c = np.sqrt(1 - elevation**2)
    d = V3(*(jnp.asarray(x, jnp.float32) for x in (c * np.cos(az), c * np.sin(az), -elevation)))
    facing = V3(*(jnp.asarray(x, jnp.float32) for x in (np.zeros(n), np.zeros(n), np.ones(n))))
    out = jax.jit(T.bend_normal)(d, facing, facing)
    for a, b in zip(out, facing):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@jax.jit
def _shade(waves, d, u, v, light):
    """For a flat surface z = 0 (outward normal +z) hit by rays ``d`` at ``(u, v)``: the bent shading normal's
    mirror direction, the refracted direction (water, 1.33) and the point light's factor from ``light``."""
    n = jax.tree.map(lambda x: jnp.broadcast_to(x, u.shape), V3(0.0, 0.0, 1.0))
    facing = V3(*(jnp.where(d.z > 0, -c, c) for c in n))
    tangent, bitangent = V3(1.0, 0.0, 0.0), V3(0.0, 1.0, 0.0)
    a, b, c = T.wave_normal(waves, u, v)
    c = jnp.maximum(c, 1e-3)
    flip = jnp.where(dot(facing, n) < 0, -1.0, 1.0)
    n_s = tangent * a + bitangent * b + n * c
    n_s = n_s * (flip * jax.lax.rsqrt(dot(n_s, n_s)))
    shading = T.bend_normal(d, facing, n_s)
    mirror = optics.reflect(d, shading)
    outward = shading * jnp.where(dot(facing, n) < 0, -1.0, 1.0)
    refr = T.refraction_below(optics.refraction(d, outward, 1.33), facing)
    to_light = V3(*(light[k] - jnp.zeros_like(u) for k in range(3)))
    g = irradiance_factor(to_light, shading)
    g = jnp.where(dot(to_light, facing) > 0, g, 0.0)
    return shading, facing, mirror, refr, g, to_light


@settings(max_examples=25)
@given(
    amplitude=st.floats(0.0, 0.2), wavelength=st.floats(0.05, 2.0), steepness=st.floats(0.0, 1.0),
    angle=st.floats(0.0, 6.3), time=st.floats(0.0, 100.0), seed=st.integers(0, 2**16),
)
def test_bent_normals_never_leak_turn_black_or_give_nan(amplitude, wavelength, steepness, angle, time, seed):
    rng = np.random.default_rng(seed)
    waves = T.gerstner_waves([(np.cos(angle), np.sin(angle)), (0.3, -1.0)], [wavelength, 0.37 * wavelength],
                             [amplitude, 0.5 * amplitude], [steepness, 0.3], time=time)
    n = 512
    # view directions from straight on to 0.01 degree from grazing, from above and from below
    elevation = np.concatenate([np.geomspace(1e-4, 1.0, n // 2), -np.geomspace(1e-4, 1.0, n // 2)])
    azimuth = rng.uniform(0, 2 * np.pi, n)
    cos_e = np.sqrt(1 - elevation**2)
    d = V3(*(jnp.asarray(x, jnp.float32) for x in (cos_e * np.cos(azimuth), cos_e * np.sin(azimuth), -elevation)))
    u, v = (jnp.asarray(rng.uniform(-3, 3, n), jnp.float32) for _ in range(2))
    light = jnp.asarray(rng.normal(size=3), jnp.float32)
    shading, facing, mirror, refr, g, to_light = _shade(waves, d, u, v, light)
    for x in (*shading, *mirror, *refr.direction, g):
        assert bool(jnp.all(jnp.isfinite(x)))
    wo = -d
    assert float(jnp.min(dot(shading, wo))) > 0.0  # the shading normal faces the viewer: no black back-faces
    # the mirror direction stays on the viewer's side (float32: -1e-6 of slack for a unit vector's rounding)
    assert float(jnp.min(dot(mirror, facing))) >= -1e-6
    # transmitted rays cross the surface; total internal reflection stays on the viewer's side
    crossing = jnp.where(refr.tir, dot(refr.direction, facing), -dot(refr.direction, facing))
    assert float(jnp.min(crossing)) >= -1e-6
    assert float(jnp.min(g)) >= 0.0  # no negative light
    below = dot(to_light, facing) <= 0
    assert float(jnp.max(jnp.where(below, g, 0.0))) == 0.0  # no light from behind the geometric surface


def test_tangent_frames_are_orthonormal_and_follow_the_planar_uvs():
    scene = jaxrt.get_preset("fig02", 8, 8).scene
    normal = V3(jnp.asarray([1.0, 0.0, 0.0]), jnp.asarray([0.0, -1.0, 0.0]), jnp.asarray([0.0, 0.0, -1.0]))
    normal = V3(normal.x, normal.y, normal.z)
    pts = V3(*(jnp.zeros(3) for _ in range(3)))
    t, b = T.tangent_frame(scene, pts, normal, jnp.zeros(3, jnp.int32))
    for a, c in ((t, t), (b, b)):
        np.testing.assert_allclose(np.asarray(dot(a, c)), 1.0, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(dot(t, b)), 0.0, atol=1e-7)
    np.testing.assert_allclose(np.asarray(dot(t, normal)), 0.0, atol=1e-7)
    # x-major: u = z, v = -y; y-major: u = x, v = z (surface_uv), so T and B point along those axes
    np.testing.assert_allclose(np.stack([np.asarray(c) for c in t])[:, 0], [0, 0, 1], atol=1e-7)
    np.testing.assert_allclose(np.stack([np.asarray(c) for c in b])[:, 0], [0, -1, 0], atol=1e-7)
    np.testing.assert_allclose(np.stack([np.asarray(c) for c in t])[:, 1], [1, 0, 0], atol=1e-7)
    np.testing.assert_allclose(np.stack([np.asarray(c) for c in b])[:, 1], [0, 0, 1], atol=1e-7)


def test_the_water_preset_is_a_pool_whose_waves_move_with_time():
    from jaxrt.scene import SceneError
    from jaxrt.scenes import at_time

    p = jaxrt.get_preset("water", 8, 8)
    row = p.scene.materials.count - 1
    assert p.scene.materials.kinds[row] == "glass"
    assert float(p.scene.materials.ior[row]) == np.float32(1.33)
    water = np.asarray(p.scene.triangles.material) == row
    np.testing.assert_allclose(np.asarray(p.scene.triangles.normal)[water], [[0, -1, 0]] * 2)  # air side up (-y)
    assert p.scene.textures.bindings == ((row, T.NORMAL),)
    later = at_time(p.scene, 1.5)
    assert float(later.textures.maps[0].time) == 1.5 and float(p.scene.textures.maps[0].time) == 0.0
    try:
        at_time(jaxrt.get_preset("cornell", 8, 8).scene, 1.0)
    except SceneError as e:
        assert "no waves" in str(e)
    else:
        raise AssertionError("at_time accepted a scene without waves")
