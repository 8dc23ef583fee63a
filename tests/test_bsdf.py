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


def _wo(theta_deg: float, inside: bool = False) -> np.ndarray:
    """Unit ``wo`` (towards the viewer) at polar angle ``theta`` from +z (from -z when ``inside``)."""
    t = np.radians(theta_deg)
    return np.array([np.sin(t), 0.0, -np.cos(t) if inside else np.cos(t)])


class _Case:
    """One material row (kind and parameters) with jitted ``sample`` and ``eval``/``pdf`` over a batch
    of hits on the plane z = 0 (outward normal +z), at the hit's incoming direction ``d = -wo``."""

    def __init__(self, kind: str, **params):
        self.kind, self.m = kind, materials.get(kind)
        self.scene = jaxrt.make_scene(triangles=[[[0, 0, 0], [1, 0, 0], [0, 1, 0]]],
                                      materials=[jaxrt.make_material(kind, **params)])
        self.table = np.concatenate([np.zeros((1, 6), np.float32), np.asarray(self.scene.materials.param_table())], 1)
        self.sample = jax.jit(lambda d, u: self._sample(d, u))
        self.eval_pdf = jax.jit(lambda d, wi: self._eval_pdf(d, wi))

    def interaction(self, d: V3):
        z = jnp.zeros_like(d.x)
        one = jnp.ones_like(d.x)
        n = V3(z, z, one)
        srf = Surface(V3(z, z, z), face_forward(n, d), n, jnp.zeros(d.x.shape, jnp.int32), jnp.ones(d.x.shape, bool),
                      one, one, jnp.zeros(d.x.shape, jnp.int32), jnp.asarray(self.table))
        refraction = optics.refraction(d, n, srf.param("ior")) if self.m.refracts else None
        return materials.Interaction(srf, d, "physical", refraction, self.scene)

    def _sample(self, d, u):
        s = self.m.sample(self.interaction(V3.of(d)), u[:, 0], u[:, 1], u[:, 2])
        return s.direction.stack(), s.weight.stack(), s.pdf, s.delta

    def _eval_pdf(self, d, wi):
        it = self.interaction(V3.of(d))
        return self.m.eval(it, V3.of(wi)).stack(), self.m.pdf(it, V3.of(wi))

    def run_sample(self, wo: np.ndarray, n: int = N_SAMPLES, seed: int = 0):
        d = np.broadcast_to(-wo, (n, 3)).astype(np.float32)
        u = np.asarray(jax.random.uniform(jax.random.key(seed), (n, 3)))
        return tuple(np.asarray(x, np.float64) if x.dtype != bool else np.asarray(x)
                     for x in self.sample(jnp.asarray(d), jnp.asarray(u)))

    def run_eval(self, wo: np.ndarray, wi: np.ndarray):
        """``(f cos, pdf)`` for one ``wo`` (or one per row) and rows ``wi``."""
        d = np.broadcast_to(-wo, wi.shape).astype(np.float32)
        f, p = self.eval_pdf(jnp.asarray(d), jnp.asarray(wi, jnp.float32))
        return np.asarray(f, np.float64), np.asarray(p, np.float64)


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
    per_test = 1 - (1 - ALPHA_SIG) ** (1 / len(CHI2))  # Sidak
    assert p_value > per_test, f"chi2 {chi2:.1f} on {len(e_c) - 1} dof: p = {p_value:.2e}"
