"""Materials behind one interface (jaxrt.materials): every registered kind answers the same
questions, its answers conserve energy, its sampling matches its pdf, and a new kind
is one class plus one registry line."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import materials, optics
from jaxrt.materials import Interaction, Lobes, Material
from jaxrt.sampling import cosine_hemisphere
from jaxrt.shading import Surface
from jaxrt.vec import V3, dot

N = 4096


def _interaction(kind: str, model: str, seed: int = 0) -> Interaction:
    """``N`` hits on a surface of normal +z, incoming directions over the whole sphere
    (from outside and from inside the medium), with the kind's default parameters."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(N, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = V3.of(jnp.asarray(d, jnp.float32))
    z, one = jnp.zeros(N), jnp.ones(N)
    n = V3(z, z, one)
    facing = jaxrt.vec.face_forward(n, d)
    scene = jaxrt.make_scene(triangles=[[[0, 0, 0], [1, 0, 0], [0, 1, 0]]],
                             materials=[jaxrt.make_material(kind, (0.6, 0.5, 0.4))])
    table = jnp.concatenate([jnp.zeros((1, 6)), scene.materials.param_table()], axis=1)
    srf = Surface(V3(z, z, z), facing, n, jnp.zeros(N, jnp.int32), jnp.ones(N, bool), one, one,
                  jnp.zeros(N, jnp.int32), table)
    refraction = optics.refraction(d, n, srf.param("ior")) if materials.get(kind).refracts else None
    return Interaction(srf, d, model, refraction, scene)


def _array(x):
    return np.zeros(N) if x is None else np.broadcast_to(np.asarray(x, np.float64), (N,))


@pytest.mark.parametrize("model", ["report", "physical"])
@pytest.mark.parametrize("kind", materials.KINDS)
def test_lobes_are_shares_of_one_and_conserve_energy(kind, model):
    it = _interaction(kind, model)
    lob = materials.get(kind).lobes(it)
    local, refl, refr = (_array(x) for x in (lob.local, lob.reflect, lob.refract))
    for w in (local, refl, refr):
        assert (w >= 0).all() and (w <= 1).all()
    total = local + refl + refr
    # float32 sums of shares of one: a few ulps.
    assert (total <= 1 + 1e-6).all()
    if kind == "emitter":
        assert lob.emitted is not None and total.max() == 0
    elif kind == "plastic":
        # The coat reflects F_o; the base shows a share (1 - F_o)(1 - F_int) / (1 - F_int rho) < 1 - F_o
        # of its albedo (the light the coating keeps inside and the base absorbs is lost).
        assert (refl > 0.03).all() and (local > 0).all() and (total < 1).all()
    elif kind in ("glass", "glass_fresnel"):
        # No absorption by default: what is not reflected is refracted.
        np.testing.assert_allclose(total, 1.0, atol=1e-6)
        assert (refl > 0).any() and (refr > 0).any()
    else:
        np.testing.assert_allclose(total, 1.0, atol=1e-6)
    assert materials.get(kind).continues == bool((refl + refr).max() > 0)


def test_glass_reflects_everything_past_the_critical_angle():
    it = _interaction("glass", "report")
    lob = materials.get("glass").lobes(it)
    tir = np.asarray(it.refraction.tir)
    assert 0 < tir.mean() < 0.5  # from inside, past asin(1 / 1.52)
    np.testing.assert_array_equal(np.asarray(lob.reflect)[tir], 1.0)
    np.testing.assert_array_equal(np.asarray(lob.refract)[tir], 0.0)


def test_cosine_sampling_has_the_cosine_density():
    """For density cos / pi, cos^2 of the polar angle is uniform on [0, 1): a
    Kolmogorov-Smirnov test (critical value 1.63 / sqrt(n) at the 1 % level)."""
    n = 20000
    u1, u2 = jax.random.uniform(jax.random.key(1), (2, n))
    normal = V3.of(jnp.asarray(np.tile([0.3, -0.5, 0.81], (n, 1)) / np.linalg.norm([0.3, -0.5, 0.81]), jnp.float32))
    wi, pdf = cosine_hemisphere(normal, u1, u2)
    cos = np.asarray(dot(wi, normal), np.float64)
    np.testing.assert_allclose(np.asarray(dot(wi, wi)), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(pdf), cos / np.pi, atol=1e-6)
    c2 = np.sort(cos**2)
    ks = np.max(np.abs(c2 - np.arange(1, n + 1) / n))
    assert ks < 1.63 / np.sqrt(n)


@pytest.mark.parametrize("kind", ["diffuse", "semi_specular"])
def test_sampled_weights_match_eval_over_pdf(kind):
    it = _interaction(kind, "physical")
    u1, u2 = jax.random.uniform(jax.random.key(2), (2, N))
    m = materials.get(kind)
    s = m.sample(it, u1, u2)
    rough = ~np.asarray(s.delta)
    assert rough.any()
    f = np.asarray(m.eval(it, s.direction).stack())[rough]
    pdf = np.asarray(m.pdf(it, s.direction))[rough]
    np.testing.assert_allclose(np.asarray(s.pdf)[rough], pdf, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(s.weight.stack())[rough], f / pdf[:, None], rtol=1e-3)
    # Monte Carlo energy: the mean weight is the albedo (diffuse) or r times it
    # plus 1 - r (the mirror lobe), within 4 standard errors.
    w = np.asarray(s.weight.stack(), np.float64)
    albedo = np.array([0.6, 0.5, 0.4])
    expected = albedo if kind == "diffuse" else 0.8 * albedo + 0.2
    np.testing.assert_allclose(w.mean(0), expected, atol=4 * w.std(0).max() / np.sqrt(N) + 1e-6)


class _Tinted(Material):
    """A test-only kind: a mirror that keeps ``tint`` of the light, the rest shown as local colour."""

    name = "tinted_mirror"
    params = (materials.Param("tint", 1, 0.5, 0.0, 1.0, "share reflected"),)
    continues = True

    def lobes(self, it):
        t = it.param("tint")
        return Lobes(local=1.0 - t, reflect=t)


def test_a_new_material_is_one_class_and_one_registry_line(monkeypatch):
    monkeypatch.setitem(materials.REGISTRY, "tinted_mirror", _Tinted())
    p = jaxrt.get_preset("fig16", 24, 24)
    mirror_rows = [i for i, k in enumerate(p.scene.materials.kinds) if k == "mirror"]
    rows = [dict(kind=k, albedo=tuple(map(float, a))) for k, a in zip(p.scene.materials.kinds,
                                                                       np.asarray(p.scene.materials.albedo))]
    full = [dict(r, kind="tinted_mirror", tint=1.0) if i in mirror_rows else r for i, r in enumerate(rows)]
    tri, sph = p.scene.triangles, p.scene.spheres
    scene = jaxrt.make_scene(
        triangles=np.asarray(tri.vertices), triangle_material=np.asarray(tri.material),
        spheres_center=np.asarray(sph.center), spheres_radius=np.asarray(sph.radius),
        spheres_material=np.asarray(sph.material), materials=[jaxrt.make_material(**r) for r in full],
    )
    # tint = 1: a perfect mirror, so the same image as fig16's mirrors.
    np.testing.assert_allclose(np.asarray(jaxrt.render(scene, p.camera, p.settings)),
                               np.asarray(jaxrt.render(p.scene, p.camera, p.settings)), atol=1e-6)
    with pytest.raises(jaxrt.SceneError, match=r"materials\[0\].tint: 2.0 is outside"):
        jaxrt.make_scene(triangles=[[[0, 0, 0], [1, 0, 0], [0, 1, 0]]],
                         materials=[jaxrt.make_material("tinted_mirror", tint=2.0)])
