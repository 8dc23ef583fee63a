"""Measured conductor colours: complex indices of refraction of gold, copper, silver and aluminium in linear sRGB.

The spectra are the tables in ``jaxrt/materials/ior/`` (``<symbol>.eta.spd``,
``<symbol>.k.spd``: wavelength in nm, then the real part ``eta`` or the
extinction ``k``), copied unchanged from Mitsuba 3's ``data/ior`` folder
(BSD-3-Clause; the files say they come from the luxpop.com database, the
same tables pbrt-v3 ships under ``scenes/spds/metals``).

:func:`rgb_ior` turns a spectrum into three numbers the way Mitsuba 3 does
in its RGB variants (``spectrum_list_to_srgb``), so that jaxrt's gold is
Mitsuba ``llvm_ad_rgb``'s gold: each of ``eta(lambda)`` and ``k(lambda)`` is
weighted by the CIE 1931 2-degree colour-matching functions over 360-830 nm
(``X = int v xbar / int ybar``, equal-energy illuminant), and the XYZ triple
is mapped to linear sRGB. This is a per-band weighted average of the index,
not the colour of the reflectance: the exact Fresnel of the averaged index
gives a normal-incidence colour within a few percent of the colour of the
spectral reflectance ``((eta - 1)^2 + k^2) / ((eta + 1)^2 + k^2)`` integrated
against the same functions (:func:`normal_reflectance_rgb`;
``docs/materials.md`` lists both), and it keeps the angular behaviour
(the Fresnel of a complex index), which a reflectance colour alone cannot.

:data:`METALS` holds the results (computed once, with colour-science, by
:func:`rgb_ior`; ``tests/test_bsdf.py`` recomputes them), so rendering never
imports colour-science.
"""

from __future__ import annotations

import pathlib

import numpy as np

#: Where the tabulated spectra live.
DATA = pathlib.Path(__file__).parent / "ior"

#: Chemical symbol of each named metal (the file names; Mitsuba's ``material`` names).
SYMBOLS = {"gold": "Au", "copper": "Cu", "silver": "Ag", "aluminium": "Al"}

#: ``name -> {"eta": (r, g, b), "k": (r, g, b)}`` from :func:`rgb_ior` (5 significant digits);
#: ``"none"`` is Mitsuba's perfect reflector (``eta = 0, k = 1``: reflectance 1 at every angle).
METALS: dict[str, dict[str, tuple[float, float, float]]] = {
    "gold": {"eta": (0.14307, 0.37494, 1.4421), "k": (3.9833, 2.3861, 1.6029)},
    "copper": {"eta": (0.20038, 0.92405, 1.1019), "k": (3.913, 2.4532, 2.1417)},
    "silver": {"eta": (0.15526, 0.11674, 0.13835), "k": (4.8284, 3.1227, 2.1465)},
    "aluminium": {"eta": (1.6575, 0.88053, 0.52113), "k": (9.224, 6.2704, 4.836)},
    "none": {"eta": (0.0, 0.0, 0.0), "k": (1.0, 1.0, 1.0)},
}
for _name, _symbol in SYMBOLS.items():  # Mitsuba's names work too
    METALS[_symbol] = METALS[_name]
METALS["aluminum"] = METALS["aluminium"]


def spectrum(metal: str, part: str) -> tuple[np.ndarray, np.ndarray]:
    """``(wavelength nm, value)`` of ``part`` (``"eta"`` or ``"k"``) of a named metal's table."""
    a = np.loadtxt(DATA / f"{SYMBOLS.get(metal, metal)}.{part}.spd", comments="#")
    return a[:, 0], a[:, 1]


def _cmfs():
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    lam = np.asarray(cmfs.wavelengths, np.float64)
    keep = (lam >= 360) & (lam <= 830)
    return lam[keep], np.asarray(cmfs.values, np.float64)[keep]


def _xyz_to_linear_srgb(xyz: np.ndarray) -> np.ndarray:
    import colour

    return np.asarray(colour.XYZ_to_RGB(xyz, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_encoding=False,
                                        chromatic_adaptation_transform=None), np.float64)


def spectrum_to_rgb(wavelengths: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``(3,)`` linear sRGB of a spectrum, weighted by the CIE 1931 CMFs under an equal-energy
    illuminant (Mitsuba 3's ``spectrum_list_to_srgb``); a constant ``c`` maps to about ``c``."""
    lam, xyz = _cmfs()
    v = np.interp(lam, wavelengths, values)
    return _xyz_to_linear_srgb((v[:, None] * xyz).sum(0) / xyz[:, 1].sum())


def rgb_ior(metal: str) -> dict[str, np.ndarray]:
    """``{"eta": (3,), "k": (3,)}``: a named metal's complex index in linear sRGB (:func:`spectrum_to_rgb`)."""
    return {part: spectrum_to_rgb(*spectrum(metal, part)) for part in ("eta", "k")}


def normal_reflectance_rgb(metal: str) -> np.ndarray:
    """``(3,)`` linear sRGB colour of the metal's spectral reflectance at normal incidence,
    ``R = ((eta - 1)^2 + k^2) / ((eta + 1)^2 + k^2)`` per wavelength, as a reflectance
    under D65 (``X = int R D65 xbar / int D65 ybar``, so ``R = 1`` is white): what the
    metal looks like head-on, for comparison with the Fresnel of :func:`rgb_ior`'s
    averaged index (``docs/materials.md``)."""
    import colour

    lam, eta = spectrum(metal, "eta")
    lam_k, k = spectrum(metal, "k")
    k = np.interp(lam, lam_k, k)
    r = ((eta - 1) ** 2 + k**2) / ((eta + 1) ** 2 + k**2)
    grid, xyz = _cmfs()
    d65 = colour.SDS_ILLUMINANTS["D65"]
    ill = np.interp(grid, np.asarray(d65.wavelengths, np.float64), np.asarray(d65.values, np.float64))
    v = np.interp(grid, lam, r) * ill
    return _xyz_to_linear_srgb((v[:, None] * xyz).sum(0) / (ill * xyz[:, 1]).sum())
