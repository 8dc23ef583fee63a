"""Independent float64 NumPy formulas for the BSDF tests (imports nothing from jaxrt).

Written from the papers, in their own notation, not from jaxrt's code:
Fresnel from complex amplitude coefficients (Born & Wolf; a dielectric is
``k = 0``, and total internal reflection falls out of the complex square
root), GGX ``D`` and Smith ``Lambda`` in the ``tan`` form of Walter et al.
2007 (eq. 33, 34) and Heitz 2014 (eq. 72, 99), and the microfacet BRDF/BTDF
of Walter et al. eq. 20-21 with ``n_i``, ``n_o`` written out. Directions are
``(n, 3)`` arrays in a frame whose ``z`` is the surface normal.
"""

from __future__ import annotations

import numpy as np


def fresnel(cos_i: np.ndarray, n: complex | np.ndarray) -> np.ndarray:
    """Unpolarised reflectance for light hitting a boundary at ``cos_i`` from a medium of index 1
    into one of complex relative index ``n`` (``eta + i k``; a real ``n < 1`` can totally reflect)."""
    cos_i = np.asarray(cos_i, np.complex128)
    n2 = np.asarray(n, np.complex128) ** 2
    # n cos_t = sqrt(n^2 - sin^2); the principal root has Im >= 0, the decaying (physical) wave.
    root = np.sqrt(n2 - (1 - cos_i**2))
    rs = (cos_i - root) / (cos_i + root)
    rp = (n2 * cos_i - root) / (n2 * cos_i + root)
    return 0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)


def ggx_d(cos_m: np.ndarray, alpha: float) -> np.ndarray:
    """``D(m) = 1 / (pi alpha^2 cos^4 (1 + tan^2 / alpha^2)^2)`` for ``cos_m > 0``, else 0."""
    c = np.asarray(cos_m, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        tan2 = (1 - c * c) / (c * c)
        d = 1.0 / (np.pi * alpha**2 * c**4 * (1 + tan2 / alpha**2) ** 2)
    return np.where(c > 0, d, 0.0)


def smith_lambda(cos: np.ndarray, alpha: float) -> np.ndarray:
    """GGX ``Lambda = (-1 + sqrt(1 + alpha^2 tan^2)) / 2``."""
    c = np.abs(np.asarray(cos, np.float64))
    tan2 = (1 - c * c) / (c * c)
    return 0.5 * (-1 + np.sqrt(1 + alpha**2 * tan2))


def g2(wo: np.ndarray, wi: np.ndarray, alpha: float) -> np.ndarray:
    """Height-correlated ``1 / (1 + Lambda(wo) + Lambda(wi))``."""
    return 1.0 / (1 + smith_lambda(wo[:, 2], alpha) + smith_lambda(wi[:, 2], alpha))


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rough_conductor_f(wo, wi, alpha, eta, k):
    """``F(wo.h) D(h) G2 / (4 cos_o cos_i)`` per channel, ``(n, 3)`` for ``eta, k`` of shape ``(3,)``."""
    h = _unit(wo + wi)
    c = np.sum(wo * h, axis=1)
    F = np.stack([fresnel(c, complex(e, kk)) for e, kk in zip(eta, k)], axis=1)
    val = ggx_d(h[:, 2], alpha) * g2(wo, wi, alpha) / (4 * wo[:, 2] * wi[:, 2])
    ok = (wo[:, 2] > 0) & (wi[:, 2] > 0)
    return np.where(ok[:, None], F * val[:, None], 0.0)


def rough_dielectric_f(wo, wi, alpha, n_o, n_i):
    """Walter et al. 2007, eq. 20 (reflection) and 21 (transmission, times ``(n_o / n_i)^2`` for
    radiance), with ``wo`` in the medium of index ``n_o`` (``wo.z > 0``) and ``wi`` in ``n_i``'s
    when ``wi.z < 0``."""
    refl = wi[:, 2] > 0
    h_r = _unit(wo + wi)
    h_t = -_unit(n_o * wo + n_i * wi)
    h_t = np.where(h_t[:, 2:3] < 0, -h_t, h_t)
    h = np.where(refl[:, None], h_r, h_t)
    om, im = np.sum(wo * h, axis=1), np.sum(wi * h, axis=1)
    F = fresnel(om, n_i / n_o)
    D, G = ggx_d(h[:, 2], alpha), g2(wo, wi, alpha)
    co, ci = np.abs(wo[:, 2]), np.abs(wi[:, 2])
    fr = F * D * G / (4 * co * ci)
    ft = np.abs(im) * np.abs(om) / (co * ci) * n_o**2 * (1 - F) * G * D / (n_o * om + n_i * im) ** 2
    ok_t = (om > 0) & (im < 0)
    return np.where(refl, fr, np.where(ok_t, ft, 0.0))
