"""The BSDF queries of every sampling material kind (``sample``, ``eval``, ``pdf``) against each other
and against independent float64 formulas (``tests/bsdf_reference.py``).

* chi-square goodness of fit of ``sample`` against ``pdf`` (Mitsuba 3's ``chi2`` test:
  histogram over ``(cos theta, phi)`` of the whole sphere, the pdf integrated per
  cell, cells of expected count < 5 pooled, Pearson's statistic, a p-value with
  a Sidak correction over all the tests), delta lobes as cells of their own;
* ``weight == eval / pdf`` for sampled directions;
* reciprocity ``f(wo, wi) == f(wi, wo)`` (``f / n_o^2`` for refraction, the ``n^2`` rule);
* energy: the directional albedo by Monte Carlo against the float64 integral of
  the reference ``f cos``, and never above one;
* known values: conductor Fresnel against the complex amplitude formula, GGX
  ``int D cos = 1``, visible normals ``int D_wo = 1``, plastic's diffuse Fresnel
  integral, and ``blend`` at ``alpha = 0`` being ``semi_specular``.

Everything is a pure function vmapped over many directions; each case is jitted
once (``_Case``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import bsdf_reference as ref
import jaxrt
from jaxrt import materials, optics
from jaxrt.materials import metals
from jaxrt.materials import microfacet as mf
from jaxrt.shading import Surface
from jaxrt.vec import V3, face_forward

N_SAMPLES = 100_000
COS_BINS, PHI_BINS, GL = 20, 20, 8  # cells over the sphere; Gauss-Legendre points per cell and axis
EVAL_ROWS = COS_BINS * GL * PHI_BINS * GL  # every eval/pdf call has this many rows (one compile)


def _wo(theta_deg: float, inside: bool = False) -> np.ndarray:
    """Unit ``wo`` (towards the viewer) at polar angle ``theta`` from +z (from -z when ``inside``)."""
    t = np.radians(theta_deg)
    return np.array([np.sin(t), 0.0, -np.cos(t) if inside else np.cos(t)])


@functools.cache
def _kernels(kind: str):
    """Jitted ``sample`` and ``eval``/``pdf`` of one kind, the material table an argument (so every
    parameter set of a kind shares one compile per batch shape)."""
    m = materials.get(kind)

    def interaction(table, d: V3):
        z = jnp.zeros_like(d.x)
        one = jnp.ones_like(d.x)
        n = V3(z, z, one)
        srf = Surface(V3(z, z, z), face_forward(n, d), n, jnp.zeros(d.x.shape, jnp.int32),
                      jnp.ones(d.x.shape, bool), one, one, jnp.zeros(d.x.shape, jnp.int32), table)
        refraction = optics.refraction(d, n, srf.param("ior")) if m.refracts else None
        return materials.Interaction(srf, d, "physical", refraction, None)  # no emitters here

    @jax.jit
    def sample(table, d, u):
        s = m.sample(interaction(table, V3.of(d)), u[:, 0], u[:, 1], u[:, 2])
        return s.direction.stack(), s.weight.stack(), s.pdf, s.delta

    @jax.jit
    def eval_pdf(table, d, wi):
        it = interaction(table, V3.of(d))
        return m.eval(it, V3.of(wi)).stack(), m.pdf(it, V3.of(wi))

    return sample, eval_pdf


class _Case:
    """One material row (kind and parameters) with jitted ``sample`` and ``eval``/``pdf`` over a batch
    of hits on the plane z = 0 (outward normal +z), at the hit's incoming direction ``d = -wo``."""

    def __init__(self, kind: str, **params):
        self.kind, self.m = kind, materials.get(kind)
        scene = jaxrt.make_scene(triangles=[[[0, 0, 0], [1, 0, 0], [0, 1, 0]]],
                                 materials=[jaxrt.make_material(kind, **params)])
        self.table = jnp.asarray(np.concatenate([np.zeros((1, 6), np.float32),
                                                 np.asarray(scene.materials.param_table())], 1))
        self._sample_k, self._eval_k = _kernels(kind)
        self.sample = functools.partial(self._sample_k, self.table)
        self.eval_pdf = functools.partial(self._eval_k, self.table)

    def run_sample(self, wo: np.ndarray, n: int = N_SAMPLES, seed: int = 0):
        d = np.broadcast_to(-wo, (n, 3)).astype(np.float32)
        u = np.asarray(jax.random.uniform(jax.random.key(seed), (n, 3)))
        return tuple(np.asarray(x, np.float64) if x.dtype != bool else np.asarray(x)
                     for x in self.sample(jnp.asarray(d), jnp.asarray(u)))

    def run_eval(self, wo: np.ndarray, wi: np.ndarray):
        """``(f cos, pdf)`` for one ``wo`` (or one per row) and rows ``wi`` (padded to
        :data:`EVAL_ROWS`, so each case compiles one shape)."""
        n = len(wi)
        assert n <= EVAL_ROWS
        wi = np.concatenate([wi, np.tile([[0.0, 0.0, 1.0]], (EVAL_ROWS - n, 1))])
        wo = np.asarray(wo, np.float64)
        if wo.ndim == 2:
            wo = np.concatenate([wo, np.tile([[0.0, 0.0, 1.0]], (EVAL_ROWS - n, 1))])
        d = np.broadcast_to(-wo, wi.shape).astype(np.float32)
        f, p = self.eval_pdf(jnp.asarray(d), jnp.asarray(wi, jnp.float32))
        return np.asarray(f, np.float64)[:n], np.asarray(p, np.float64)[:n]


@functools.cache
def case(name: str) -> _Case:
    kind, params = CASES[name]
    return _Case(kind, **params)


#: name -> (kind, parameters): every kind that samples, rough ones at alphas a histogram resolves.
CASES = {
    "diffuse": ("diffuse", dict(albedo=(0.6, 0.5, 0.4))),
    "semi_specular": ("semi_specular", dict(albedo=(0.6, 0.5, 0.4), reflectance=0.6)),
    "mirror": ("mirror", {}),
    "glass": ("glass", dict(ior=1.5)),
    "glass_fresnel": ("glass_fresnel", dict(ior=1.5)),
    "conductor": ("conductor", dict(metal="gold")),
    "rough_conductor": ("rough_conductor", dict(metal="gold", alpha=0.3)),
    "dielectric": ("dielectric", dict(ior=1.5)),
    "rough_dielectric": ("rough_dielectric", dict(ior=1.5, alpha=0.3)),
    "plastic": ("plastic", dict(albedo=(0.6, 0.5, 0.4), ior=1.5)),
    "blend": ("blend", dict(albedo=(0.6, 0.5, 0.4), reflectance=0.5, metal="copper", alpha=0.3)),
}


def _plastic_coat_probability(wo, rho, ior):
    F = float(ref.fresnel(wo[2], ior))
    w_s = 1.0 / (1.0 + np.mean(rho))
    return F * w_s / (F * w_s + (1 - F) * (1 - w_s))


def _delta_shares(name: str, wo: np.ndarray) -> tuple[float, float]:
    """``(reflect, refract)`` probabilities of the delta lobes, from the float64 reference."""
    kind, p = CASES[name]
    c = abs(wo[2])
    n_rel = p.get("ior", 1.52) if wo[2] > 0 else 1.0 / p.get("ior", 1.52)  # index behind / in front
    R = float(ref.fresnel(c, n_rel))
    if kind in ("mirror", "conductor"):
        return 1.0, 0.0
    if kind in ("glass_fresnel", "dielectric"):
        return R, 1.0 - R
    if kind == "glass":  # §8: all refracted, all reflected under total internal reflection
        return (1.0, 0.0) if R >= 1.0 - 1e-12 else (0.0, 1.0)
    if kind == "semi_specular":
        return 1.0 - p["reflectance"], 0.0
    if kind == "plastic":
        return _plastic_coat_probability(wo, p["albedo"], p["ior"]), 0.0
    return 0.0, 0.0


def _cell_integrals(c: _Case, wo: np.ndarray) -> np.ndarray:
    """``(COS_BINS, PHI_BINS)`` integral of the pdf over each cell (Gauss-Legendre per cell)."""
    x, w = np.polynomial.legendre.leggauss(GL)
    ce = np.linspace(-1, 1, COS_BINS + 1)
    pe = np.linspace(0, 2 * np.pi, PHI_BINS + 1)
    cos = (0.5 * (ce[:-1, None] + ce[1:, None]) + 0.5 * np.diff(ce)[:, None] * x).ravel()  # (COS_BINS*GL,)
    phi = (0.5 * (pe[:-1, None] + pe[1:, None]) + 0.5 * np.diff(pe)[:, None] * x).ravel()
    C, P = np.meshgrid(cos, phi, indexing="ij")
    s = np.sqrt(np.maximum(1 - C**2, 0))
    wi = np.stack([s * np.cos(P), s * np.sin(P), C], -1).reshape(-1, 3)
    _, pdf = c.run_eval(wo, wi)
    pdf = pdf.reshape(COS_BINS, GL, PHI_BINS, GL)
    weights = np.einsum("i,j->ij", w, w)[None, :, None, :] * (np.diff(ce)[0] / 2) * (np.diff(pe)[0] / 2)
    return (pdf * weights).sum(axis=(1, 3))


#: (case, theta_o in degrees, from inside) of every chi-square test (for the Sidak correction).
CHI2 = [(k, t, False) for k in CASES for t in (30.0, 75.0)] + [
    (k, t, True) for k in ("glass", "glass_fresnel", "dielectric", "rough_dielectric") for t in (30.0, 60.0)]
ALPHA_SIG = 0.01  # family-wise significance: the chance that a correct sampler fails any of these tests


@pytest.mark.parametrize("name,theta,inside", CHI2, ids=[f"{k}-{t:g}{'-in' if i else ''}" for k, t, i in CHI2])
def test_sampling_matches_pdf_chi2(name, theta, inside):
    c = case(name)
    wo = _wo(theta, inside)
    wi, weight, pdf, delta = c.run_sample(wo)
    valid = weight.max(axis=1) > 0
    rough = valid & ~delta
    cos = np.clip(wi[:, 2], -1, 1)
    phi = np.mod(np.arctan2(wi[:, 1], wi[:, 0]), 2 * np.pi)
    hist, _, _ = np.histogram2d(cos[rough], phi[rough], bins=[COS_BINS, PHI_BINS], range=[[-1, 1], [0, 2 * np.pi]])
    same_side = np.sign(wi[:, 2]) == np.sign(wo[2])
    obs_delta = [np.sum(valid & delta & same_side), np.sum(valid & delta & ~same_side)]
    expected = N_SAMPLES * _cell_integrals(c, wo).ravel()
    exp_delta = [N_SAMPLES * s for s in _delta_shares(name, wo)]
    per_test = 1 - (1 - ALPHA_SIG) ** (1 / len(CHI2))  # Sidak
    # The delta shares on their own too (one cell among hundreds weighs little in the chi-square):
    # binomial counts within the two-sided z of the same significance.
    z = stats.norm.isf(per_test / 2)
    for o_d, e_d in zip(obs_delta, exp_delta):
        q = e_d / N_SAMPLES
        assert abs(o_d - e_d) <= z * np.sqrt(N_SAMPLES * q * (1 - q)) + 1e-9, f"delta share {o_d} vs {e_d:.1f}"
    observed = np.concatenate([hist.ravel(), obs_delta, [np.sum(~valid)]])
    expected = np.concatenate([expected, exp_delta, [N_SAMPLES - expected.sum() - sum(exp_delta)]])
    expected = np.maximum(expected, 0.0)
    # A cell the pdf says is empty must be empty (no pooling can hide that).
    assert observed[expected == 0].sum() == 0, "samples where the pdf is zero"
    # Pool the cells of expected count < 5 (Pearson's statistic needs about 5 each).
    e, o = expected, observed
    pool = e < 5
    e_c = np.concatenate([e[~pool], [e[pool].sum()]]) if pool.any() else e
    o_c = np.concatenate([o[~pool], [o[pool].sum()]]) if pool.any() else o
    if e_c[-1] < 5 and len(e_c) > 1:  # a pooled cell still too small joins the smallest other one
        j = np.argmin(e_c[:-1])
        e_c[j] += e_c[-1]
        o_c[j] += o_c[-1]
        e_c, o_c = e_c[:-1], o_c[:-1]
    keep = e_c > 0
    e_c, o_c = e_c[keep], o_c[keep]
    if len(e_c) == 1:  # everything in one cell (a pure delta): the counts must agree exactly
        assert o_c[0] == N_SAMPLES
        return
    chi2 = np.sum((o_c - e_c) ** 2 / e_c)
    p_value = stats.chi2.sf(chi2, len(e_c) - 1)
    assert p_value > per_test, f"chi2 {chi2:.1f} on {len(e_c) - 1} dof: p = {p_value:.2e}"


@functools.cache
def _leggauss(n: int):
    """Gauss-Legendre nodes and weights on [-1, 1] (cached: numpy solves an eigenproblem, O(n^3))."""
    return np.polynomial.legendre.leggauss(n)


def _sphere_quadrature(n_cos: int = 96, n_phi: int = 96, lo: float = -1.0, hi: float = 1.0):
    """Directions and weights of a Gauss-Legendre rule over ``cos`` in ``[lo, hi]`` and ``phi``."""
    x, w = _leggauss(n_cos)
    cos, wc = lo + (hi - lo) * 0.5 * (x + 1), (hi - lo) * 0.5 * w
    xp, wp = _leggauss(n_phi)
    phi, wph = np.pi * (xp + 1), np.pi * wp
    C, P = np.meshgrid(cos, phi, indexing="ij")
    s = np.sqrt(np.maximum(1 - C**2, 0))
    dirs = np.stack([s * np.cos(P), s * np.sin(P), C], -1).reshape(-1, 3)
    return dirs, np.outer(wc, wph).ravel()


ROUGH = ["diffuse", "semi_specular", "rough_conductor", "rough_dielectric", "plastic", "blend"]


@pytest.mark.parametrize("name,inside", [(k, False) for k in ROUGH] + [("rough_dielectric", True)])
def test_sampled_weight_is_eval_over_pdf(name, inside):
    c = case(name)
    wo = _wo(30.0, inside)
    wi, weight, pdf, delta = c.run_sample(wo)
    rough = (pdf > 0) & ~delta
    assert rough.mean() > 0.3
    idx = np.nonzero(rough)[0][:EVAL_ROWS]
    f, p = c.run_eval(wo, wi[idx])
    # float32 evaluations of one formula reached two ways (the sample's own and eval's):
    # a few ulps, more where a grazing cosine divides.
    np.testing.assert_allclose(pdf[idx], p, rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(weight[idx], f / p[:, None], rtol=2e-3, atol=1e-6)


def _pairs(n: int, seed: int, transmit: bool = False):
    """Random unit ``wo`` above the surface and ``wi`` above (or below, ``transmit``), away from grazing."""
    rng = np.random.default_rng(seed)
    def hemi():
        v = rng.normal(size=(n, 3))
        v[:, 2] = np.abs(v[:, 2]) + 0.05
        return v / np.linalg.norm(v, axis=1, keepdims=True)
    wo, wi = hemi(), hemi()
    if transmit:
        wi[:, 2] *= -1
    return wo, wi


@pytest.mark.parametrize("name", ROUGH)
def test_reciprocity(name):
    """``f(wo, wi) = f(wi, wo)`` with ``f = eval / |cos_i|``; across a boundary the radiance BTDF
    obeys ``f(wo, wi) / n_o^2 = f(wi, wo) / n_i^2`` (Veach 1997, §5.2)."""
    c = case(name)
    sets = [(False, 1.0, 1.0)]
    if c.m.refracts:
        ior = CASES[name][1]["ior"]
        sets += [(True, 1.0, ior)]  # wo outside, wi inside
    for transmit, n_o, n_i in sets:
        wo, wi = _pairs(4000, 3, transmit)
        f_oi, _ = c.run_eval(wo, wi)
        f_io, _ = c.run_eval(wi, wo)
        f_oi = f_oi / np.abs(wi[:, 2:3])
        f_io = f_io / np.abs(wo[:, 2:3])
        # (random pairs across a boundary are often not joined by any microfacet: f = 0 both ways)
        assert (f_oi > 0).mean() > (0.1 if transmit else 0.5)
        # float32 f of one formula at swapped arguments: a few ulps of the larger.
        np.testing.assert_allclose(f_oi / n_o**2, f_io / n_i**2, rtol=2e-3, atol=1e-5)


def test_rough_kinds_match_the_float64_formulas():
    """``eval`` of rough_conductor and rough_dielectric against Walter et al.'s f written out in float64."""
    alpha = 0.3
    gold = metals.METALS["gold"]
    wo, wi = _pairs(4000, 5)
    f, _ = case("rough_conductor").run_eval(wo, wi)
    expected = ref.rough_conductor_f(wo, wi, alpha, gold["eta"], gold["k"]) * wi[:, 2:3]
    # float32 against float64, products of a few well-conditioned factors
    np.testing.assert_allclose(f, expected, rtol=1e-3, atol=1e-6)
    c = case("rough_dielectric")
    for transmit in (False, True):
        wo, wi = _pairs(4000, 6, transmit)
        for side, (n_o, n_i) in ((1, (1.0, 1.5)), (-1, (1.5, 1.0))):  # wo outside, then inside
            o, i = wo * [1, 1, side], wi * [1, 1, side]
            f, _ = c.run_eval(o, i)
            expected = ref.rough_dielectric_f(wo, wi, alpha, n_o, n_i) * np.abs(wi[:, 2])
            np.testing.assert_allclose(f[:, 0], expected, rtol=2e-3, atol=1e-5)


def _albedo_reference(name: str, wo: np.ndarray) -> np.ndarray:
    """Directional albedo ``int f cos`` of the reference formulas by float64 quadrature (``(3,)``),
    with refraction counted as energy (``f_t`` over ``n_o^2 / n_i^2``)."""
    kind, p = CASES[name]
    dirs, w = _sphere_quadrature(200, 96, 0.0, 1.0)
    if kind == "rough_conductor" or kind == "blend":
        m = metals.METALS[p["metal"]]
        wos = np.broadcast_to(wo, dirs.shape)
        a = (ref.rough_conductor_f(wos, dirs, p["alpha"], m["eta"], m["k"]) * dirs[:, 2:3] * w[:, None]).sum(0)
        return a if kind == "rough_conductor" else p["reflectance"] * np.asarray(p["albedo"]) + (1 - p["reflectance"]) * a
    if kind == "rough_dielectric":
        n_o, n_i = (1.0, p["ior"]) if wo[2] > 0 else (p["ior"], 1.0)
        up = wo * [1, 1, np.sign(wo[2])]
        total = 0.0
        for sign in (1, -1):
            d = dirs * [1, 1, sign]
            f = ref.rough_dielectric_f(np.broadcast_to(up, d.shape), d, p["alpha"], n_o, n_i)
            scale = 1.0 if sign > 0 else (n_i / n_o) ** 2
            total += (f * np.abs(d[:, 2]) * w).sum() * scale
        return np.full(3, total)
    if kind == "plastic":
        rho, ior = np.asarray(p["albedo"]), p["ior"]
        F_o = float(ref.fresnel(abs(wo[2]), ior))
        x, wx = _leggauss(200)
        c = 0.5 * (x + 1)
        F_ext = (ref.fresnel(c, ior) * 2 * c * 0.5 * wx).sum()
        F_int = 1 - (1 - F_ext) / ior**2
        return F_o + (1 - F_o) * (1 - F_int) * rho / (1 - F_int * rho)
    raise KeyError(name)


ENERGY = [("rough_conductor", False), ("blend", False), ("plastic", False), ("rough_dielectric", False),
          ("rough_dielectric", True)]


@pytest.mark.parametrize("theta", [30.0, 75.0])
@pytest.mark.parametrize("name,inside", ENERGY)
def test_white_furnace_albedo(name, inside, theta):
    """The Monte Carlo albedo (mean sample weight, refraction's ``eta^2`` divided out) equals the
    float64 integral of the reference ``f cos`` within 4 standard errors, and is at most one."""
    c = case(name)
    wo = _wo(theta, inside)
    wi, weight, pdf, delta = c.run_sample(wo)
    if c.m.refracts:
        eta = 1.0 / CASES[name][1]["ior"] if not inside else CASES[name][1]["ior"]
        through = np.sign(wi[:, 2]) != np.sign(wo[2])
        weight = np.where(through[:, None], weight / eta**2, weight)
    mean, se = weight.mean(0), weight.std(0) / np.sqrt(len(weight))
    expected = _albedo_reference(name, wo)
    # 4 standard errors, plus 1e-3 for the quadrature of a peaked lobe and float32 weights.
    np.testing.assert_allclose(mean, expected, atol=4 * se.max() + 1e-3)
    assert (mean <= 1 + 4 * se).all() and (expected <= 1 + 1e-6).all()


@pytest.mark.parametrize("name", ["dielectric", "glass_fresnel"])
def test_smooth_dielectric_scales_refracted_radiance_by_eta_squared(name):
    c = case(name)
    for inside, eta in ((False, 1 / 1.5), (True, 1.5)):
        wo = _wo(30.0, inside)
        wi, weight, _, delta = c.run_sample(wo, n=N_SAMPLES)
        through = np.sign(wi[:, 2]) != np.sign(wo[2])
        assert delta.all() and 0.5 < through.mean() < 1
        # the reflected sample carries 1, the refracted one eta^2 (float32 of 1 / 1.5^2)
        np.testing.assert_allclose(weight[through], eta**2, rtol=1e-6)
        np.testing.assert_allclose(weight[~through], 1.0, rtol=1e-6)


def test_conductor_fresnel_known_values():
    c = np.linspace(0, 1, 257)
    fresnel = jax.jit(optics.fresnel_conductor)
    for name in ("gold", "copper", "silver", "aluminium"):
        m = metals.METALS[name]
        for e, k in zip(m["eta"], m["k"]):
            got = np.asarray(fresnel(jnp.asarray(c, jnp.float32), jnp.float32(e), jnp.float32(k)), np.float64)
            # against the complex amplitude coefficients in float64: float32 rounding
            np.testing.assert_allclose(got, ref.fresnel(c, complex(e, k)), rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(got[-1], ((e - 1) ** 2 + k**2) / ((e + 1) ** 2 + k**2), rtol=1e-6)
            assert got[0] == 1.0
    # a real index is a dielectric: the same as fresnel_dielectric (from outside, eta = 1 / n)
    c32 = jnp.asarray(c, jnp.float32)
    np.testing.assert_allclose(np.asarray(fresnel(c32, jnp.float32(1.5), jnp.float32(0.0))),
                               np.asarray(jax.jit(optics.fresnel_dielectric)(c32, 1 / 1.5).r), atol=2e-6)
    # "none" (eta 0, k 1) reflects everything at every angle
    np.testing.assert_allclose(np.asarray(fresnel(c32, jnp.float32(0.0), jnp.float32(1.0))), 1.0, atol=1e-6)


@pytest.mark.parametrize("alpha", [0.05, 0.3, 1.0])
def test_ggx_is_normalised(alpha):
    """``int D(m) cos theta_m dm = 1`` and, for two ``wo``, ``int D_wo(m) dm = 1`` (Heitz 2014 eq. 4, 2018)."""
    # cos theta_m on a grid dense near 1 (the peak of a small alpha): 1 - 10^x
    x, wx = _leggauss(200)
    u = 10.0 ** (-9 + 4.5 * (x + 1))  # 1 - cos in [1e-9, 1]
    wu = wx * 4.5 * np.log(10) * u
    cos = 1 - u
    sin = np.sqrt(1 - cos**2)
    D = np.asarray(jax.jit(mf.ggx_d)(V3.of(jnp.asarray(np.stack([0 * cos, sin, cos], -1), jnp.float32)), alpha))
    # float32 D on a float64 rule: 1e-4
    np.testing.assert_allclose((2 * np.pi * D * cos * wu).sum(), 1.0, rtol=1e-4)
    np.testing.assert_allclose(D, ref.ggx_d(cos, alpha), rtol=1e-4)
    dirs, w = _sphere_quadrature(256, 128, 0.0, 1.0)
    m = V3.of(jnp.asarray(dirs, jnp.float32))
    for theta in (30.0, 75.0):
        wo = _wo(theta)
        pdf = np.asarray(jax.jit(mf.visible_normal_pdf)(V3(*map(jnp.float32, wo)), m, alpha), np.float64)
        tol = 1e-3 if alpha >= 0.3 else 2e-2  # alpha = 0.05 is a spike this rule only roughly resolves
        np.testing.assert_allclose((pdf * w).sum(), 1.0, rtol=tol)
    wo, wi = _pairs(1000, 7)
    g = np.asarray(jax.jit(mf.smith_g2)(V3.of(jnp.asarray(wo, jnp.float32)), V3.of(jnp.asarray(wi, jnp.float32)),
                                        alpha))
    np.testing.assert_allclose(g, ref.g2(wo, wi, alpha), rtol=1e-5)


def test_fresnel_diffuse_reflectance():
    x, w = _leggauss(200)
    etas = np.array([1 / 1.5, 1 / 1.33, 1.33, 1.5, 2.0])
    got = np.asarray(jax.jit(optics.fresnel_diffuse_reflectance)(jnp.asarray(etas, jnp.float32)))
    for eta, g in zip(etas, got):
        # reference: light from the n_from side, eta = n_from / n_to, i.e. relative index 1 / eta;
        # from the dense side everything below the critical cosine is reflected (the kink), so
        # integrate the rest with its own rule
        c_crit = np.sqrt(1 - 1 / eta**2) if eta > 1 else 0.0
        c = c_crit + (1 - c_crit) * 0.5 * (x + 1)
        expected = c_crit**2 + (ref.fresnel(c, 1 / eta) * 2 * c * (1 - c_crit) * 0.5 * w).sum()
        # 8-point rule in float32 against a 200-point float64 one
        np.testing.assert_allclose(g, expected, atol=2e-4)


def test_blend_at_zero_roughness_is_semi_specular():
    """With the conductor's defaults (``metal="none"``) and ``alpha = 0``, ``blend`` is the report's
    semi-specular surface: the same directions, weights, pdfs and delta flags."""
    a = _Case("blend", albedo=(0.6, 0.5, 0.4), reflectance=0.6, alpha=0.0)
    b = case("semi_specular")
    wo = _wo(40.0)
    sa, sb = a.run_sample(wo), b.run_sample(wo)
    for x, y in zip(sa, sb):
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)  # the same float32 computations
    wo, wi = _pairs(EVAL_ROWS, 8)
    for x, y in zip(a.run_eval(wo, wi), b.run_eval(wo, wi)):
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)


def _scene(**material):
    return jaxrt.make_scene(triangles=[[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], materials=[material])


def test_named_metals_and_validation():
    s = _scene(kind="rough_conductor", metal="gold", alpha=0.2)
    np.testing.assert_allclose(np.asarray(s.materials.params["eta"][0]), metals.METALS["gold"]["eta"], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(s.materials.params["k"][0]), metals.METALS["gold"]["k"], rtol=1e-6)
    # explicit numbers win over the preset
    s = _scene(kind="conductor", metal="gold", k=(3.0, 2.0, 1.0))
    np.testing.assert_allclose(np.asarray(s.materials.params["k"][0]), (3.0, 2.0, 1.0))
    assert materials.get("blend").presets["metal"]["Cu"] == metals.METALS["copper"]
    with pytest.raises(jaxrt.SceneError, match=r"^materials\[0\]\.metal: unknown metal 'brass'; use one of gold"):
        _scene(kind="conductor", metal="brass")
    with pytest.raises(jaxrt.SceneError, match=r"^materials\[0\]\.alpha: 2.0 is outside \[0.0, 1.0\]; use a GGX alpha"):
        _scene(kind="rough_dielectric", alpha=2.0)
    with pytest.raises(jaxrt.SceneError, match=r"^materials\[0\]\.specular: \[1.5, 1.0, 1.0\] has a component above 1"):
        _scene(kind="conductor", specular=(1.5, 1.0, 1.0))
    with pytest.raises(jaxrt.SceneError, match=r"^materials\[0\]\.eta: .* negative"):
        _scene(kind="conductor", eta=(-1.0, 0.2, 0.2))
    with pytest.raises(jaxrt.SceneError, match=r"^materials\[0\]: unknown field 'metl'; a conductor material has .*metal"):
        _scene(kind="conductor", metl="gold")


#: Mitsuba 3.9.1 ``scalar_rgb`` ``conductor`` with ``material=Au/Cu/Ag/Al`` (``mi.traverse``'s
#: ``eta.value``, ``k.value``), printed once on the development machine (Mitsuba is not in CI).
MITSUBA_RGB = {
    "gold": ((0.143036, 0.375307, 1.44205), (3.983, 2.38556, 1.60336)),
    "copper": ((0.201005, 0.92375, 1.10222), (3.91326, 2.45305, 2.14209)),
    "silver": ((0.155276, 0.116728, 0.138388), (4.82835, 3.12222, 2.1469)),
    "aluminium": ((1.6575, 0.880405, 0.521244), (9.22381, 6.2695, 4.837)),
}


def test_metal_colours_from_the_spectra():
    for name, (eta, k) in MITSUBA_RGB.items():
        got = metals.rgb_ior(name)
        # the table is these numbers to 5 significant digits
        np.testing.assert_allclose(got["eta"], metals.METALS[name]["eta"], rtol=6e-5)
        np.testing.assert_allclose(got["k"], metals.METALS[name]["k"], rtol=6e-5)
        # Mitsuba integrates its own CMF table in 1000 steps: agreement to 0.5 % (copper's red
        # eta, the smallest number, differs most: 0.3 %)
        np.testing.assert_allclose(got["eta"], eta, rtol=5e-3)
        np.testing.assert_allclose(got["k"], k, rtol=5e-3)
        # head-on colour of the spectral reflectance vs the Fresnel of the averaged index: within 6 %
        e, kk = np.asarray(metals.METALS[name]["eta"]), np.asarray(metals.METALS[name]["k"])
        np.testing.assert_allclose(((e - 1) ** 2 + kk**2) / ((e + 1) ** 2 + kk**2), metals.normal_reflectance_rgb(name),
                                   rtol=0.06)


def test_third_uniform_is_uniform_and_independent():
    """The ``u3`` a kind derives when an integrator passes two numbers: uniform on [0, 1)
    (Kolmogorov-Smirnov, 1.63 / sqrt(n) is the 1 % critical value) and uncorrelated with its inputs
    (|r| < 4 / sqrt(n), four standard errors of a correlation of independent numbers)."""
    n = 100_000
    u1, u2 = jax.random.uniform(jax.random.key(11), (2, n))
    u3 = np.asarray(jax.jit(materials.third_uniform)(u1, u2), np.float64)
    assert u3.min() >= 0 and u3.max() < 1
    ks = np.max(np.abs(np.sort(u3) - np.arange(1, n + 1) / n))
    assert ks < 1.63 / np.sqrt(n)
    for u in (u1, u2):
        assert abs(np.corrcoef(np.asarray(u), u3)[0, 1]) < 4 / np.sqrt(n)
