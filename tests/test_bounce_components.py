"""The bounce loop on component arrays (integrators/whitted._shade_components).

With the fast kernel and a point light every bounce (depth 0 included) is
shaded on three ``(B,)`` arrays per vector; ``_shade_split`` on ``(B, 3)``
arrays is what the plain kernel, area lights and the dense loop use. The
formulas are the same, so the two paths must give the same image.
"""

import jax
import numpy as np
import pytest

import jaxrt
from jaxrt.integrators import whitted

N = 40

CASES = {
    "fig16 mirrors": ("fig16", {}),
    "fig17 smoked glass": ("fig17_smoked", {}),
    "fig29 tree": ("fig29", {}),
    "fig29 physical, stochastic": ("fig29", {"model": "physical", "branching": "stochastic", "spp": 2}),
}


def _render(preset, settings):
    return np.asarray(jax.jit(lambda sc, cam: jaxrt.render_image(sc, cam, settings))(preset.scene, preset.camera))


@pytest.mark.parametrize("case", list(CASES))
def test_component_bounces_equal_the_vector_bounces(case, monkeypatch):
    name, changes = CASES[case]
    preset = jaxrt.get_preset(name, N, N)
    settings = preset.settings.replace(**changes)
    calls = []
    real = whitted._shade_components
    monkeypatch.setattr(whitted, "_shade_components", lambda *a: calls.append(1) or real(*a))
    new = _render(preset, settings)
    assert calls, "the fast kernel with a point light shades on component arrays"
    monkeypatch.setattr(whitted, "_components", lambda *a: False)
    calls.clear()
    old = _render(preset, settings)
    assert not calls
    assert np.isfinite(new).all() and np.ptp(new) > 0.1
    # Same formulas in the same order; the programs fuse them differently, and
    # XLA may contract a multiply-add in one and not the other. A few ulps of a
    # direction grow along a path (up to 20 bounces inside glass, where total
    # internal reflection keeps rays near grazing), so single pixels may move
    # by up to 1e-4 (9e-5 seen on fig29 at 200 x 200); the mean stays at ulps.
    np.testing.assert_allclose(new, old, rtol=0, atol=2e-4)
    assert np.abs(new - old).mean() < 1e-6
