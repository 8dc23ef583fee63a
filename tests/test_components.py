"""The direct-light integrator on component arrays (integrators/report.radiance_components).

With the fast kernel and a point light, ``render_points`` traces camera rays as
three ``(N,)`` direction arrays end to end (docs/performance.md says why). The
``(N, 3)`` path, ``report.radiance``, is still what area lights and the bounce
loop's callers use, so the two must agree.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import accel
from jaxrt.integrators import report
from jaxrt.lights import RandomContext
from jaxrt.trace import make_intersector

W, H = 40, 32


def _both(scene, camera, settings):
    ids = jnp.arange(camera.width * camera.height, dtype=jnp.int32)
    intr = make_intersector("fast", settings.method)

    @jax.jit
    def run(scene, camera):
        px, py = accel.pixel_centres(ids, camera.width)
        new = report.radiance_components(scene, camera, px, py, settings, intr)
        o, d = accel.primary_rays(camera, px, py)
        old = report.radiance(scene, o, d, settings, intr, RandomContext(0, ids, 0, 0))
        return new, old

    return (np.asarray(a) for a in run(scene, camera))


def _emitter_scene():
    # The Cornell box with its two back-wall triangles turned into an emitter
    # and a sphere added: every branch of the component path at once.
    p = jaxrt.get_preset("cornell", W, H)
    tri = p.scene.triangles
    back = np.argsort(np.asarray(tri.vertices)[:, :, 2].mean(axis=1))[-2:]  # deepest two
    material = np.asarray(tri.material).copy()
    n_mat = p.scene.materials.count
    material[back] = n_mat
    rows = [dict(kind="diffuse", albedo=tuple(map(float, a))) for a in np.asarray(p.scene.materials.albedo)]
    scene = jaxrt.make_scene(
        triangles=np.asarray(tri.vertices), triangle_material=material,
        spheres_center=[[0.0, 0.0, 0.0]], spheres_radius=[0.2], spheres_material=[0],
        materials=[jaxrt.make_material(**r) for r in rows] + [jaxrt.make_material("emitter", (1.0, 1.0, 1.0))],
        light_position=np.asarray(p.scene.light.position), light_power=np.asarray(p.scene.light.power),
    )
    return scene, p.camera, p.settings


CASES = {
    "cornell": lambda: (lambda p: (p.scene, p.camera, p.settings))(jaxrt.get_preset("cornell", W, H)),
    "cornell physical": lambda: (lambda p: (p.scene, p.camera, p.settings.replace(model="physical")))(
        jaxrt.get_preset("cornell", W, H)),
    "flat": lambda: (lambda p: (p.scene, p.camera, p.settings))(jaxrt.get_preset("fig02", W, H)),
    "no shadows": lambda: (lambda p: (p.scene, p.camera, p.settings))(jaxrt.get_preset("fig07", W, H)),
    "spheres, inverse": lambda: (lambda p: (p.scene, p.camera, p.settings.replace(method="inverse")))(
        jaxrt.get_preset("fig15", W, H)),
    "emitter and sphere": _emitter_scene,
}


@pytest.mark.parametrize("case", list(CASES))
def test_component_path_equals_the_vector_path(case):
    scene, camera, settings = CASES[case]()
    new, old = _both(scene, camera, settings)
    assert np.isfinite(new).all() and new.shape == (W * H, 3)
    assert np.ptp(new) > 0.1  # a real picture, not a constant
    # The same formulas in the same order; only the fusions around them
    # differ, and XLA may contract a multiply-add in one and not the other:
    # a few float32 ulps of colours of order 1.
    np.testing.assert_allclose(new, old, rtol=1e-6, atol=1e-6)


def test_emitter_pixels_show_the_light_power():
    scene, camera, settings = _emitter_scene()
    new, _ = _both(scene, camera, settings)
    power = np.asarray(scene.light.power)
    is_power = np.all(new == power, axis=1)
    assert 0.05 < is_power.mean() < 0.9  # the back wall is part of the frame, not all of it


def test_render_takes_the_component_path_for_the_fast_kernel(monkeypatch):
    p = jaxrt.get_preset("cornell", W, H)
    calls = []
    real = report.radiance_components
    monkeypatch.setattr(report, "radiance_components", lambda *a: calls.append(1) or real(*a))
    jaxrt.render_image(p.scene, p.camera, p.settings)  # traced afresh: render_image is not jitted
    assert calls
    calls.clear()
    jaxrt.render_image(p.scene, p.camera, p.settings.replace(kernel="plain"))
    assert not calls  # the plain kernel keeps the (N, 3) reference path
