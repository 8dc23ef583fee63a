"""The integrator registry and the intersector registry: choosing, refusing, agreeing."""

from __future__ import annotations

import numpy as np
import pytest

import jaxrt
from jaxrt import accel, integrators

SIZE = 24


def _render(name, **changes):
    p = jaxrt.get_preset(name, SIZE, SIZE)
    return np.asarray(jaxrt.render(p.scene, p.camera, p.settings.replace(**changes)))


def test_registry_lists_direct_whitted_path_and_photon():
    assert set(integrators.REGISTRY) == {"direct", "whitted", "path", "photon"}
    assert integrators.NAMES[0] == "auto"
    for integrator in integrators.REGISTRY.values():
        assert integrator.description


def test_auto_is_direct_for_diffuse_scenes_and_whitted_for_mirrors():
    np.testing.assert_array_equal(_render("cornell"), _render("cornell", integrator="direct"))
    np.testing.assert_array_equal(_render("fig16"), _render("fig16", integrator="whitted"))


def test_direct_shows_only_local_terms_so_mirrors_are_black():
    direct, whitted = _render("fig16", integrator="direct"), _render("fig16")
    black = np.all(direct == 0.0, axis=-1)
    assert 0.02 < black.mean() < 0.5  # the mirror sphere and block
    assert whitted[black].max() > 0.1  # which whitted fills with reflections
    np.testing.assert_array_equal(direct[~black], whitted[~black])  # diffuse pixels alike


def test_unknown_integrator_and_kernel_are_refused_with_the_choices():
    with pytest.raises(jaxrt.SettingsError, match="integrator: unknown integrator 'bdpt'; use one of auto"):
        jaxrt.Settings(integrator="bdpt")
    with pytest.raises(jaxrt.SettingsError, match="kernel: unknown kernel 'embree'; use one of auto, fast, bvh, plain"):
        jaxrt.Settings(kernel="embree")


def test_every_intersector_declares_its_capabilities():
    for name, cls in accel.REGISTRY.items():
        it = accel.make_intersector(name, "moller-trumbore")
        assert {"closest", "occluded"} <= it.capabilities <= accel.CAPABILITIES
        assert it.name == name


@pytest.mark.parametrize("name", ["fig15", "fig17", "fig35"])  # spheres; glass; a jittered light grid
def test_every_intersector_renders_the_same(name):
    """The brute-force kernel and the reference agree except on rays along an edge
    (the kernels' edge slacks differ, so such a ray may land on the neighbour)."""
    fast, plain = _render(name), _render(name, kernel="plain")
    differs = np.abs(fast - plain).max(-1) > 1e-4
    assert differs.mean() < 0.02
