"""Inverse rendering (issue 17): scene parameters recovered from a target image by gradient descent.

Three problems on one small scene (a white wall, a blue panel in front of
its left half, a red sphere straddling the panel's edge), each from a stated
start to a stated tolerance, in float32 as a user would run them, with optax's
Adam. All three share one compiled value-and-gradient program: the squared
difference of the edge-sampled pixel-area image (:func:`jaxrt.diff.render_image`)
from the target; what is not being recovered is held at its true value. The
colour and the light are smooth parameters; the sphere's position needs the
visibility term: with the interior term alone its gradient has the wrong
sign along x (see test_gradients.py).
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import jaxrt
from jaxrt import diff

W = H = 16
SETTINGS = jaxrt.Settings(integrator="direct", shadows=False, kernel="plain")


def quad(a, b, c, d):
    return [[a, b, c], [a, c, d]]


def scene_and_camera():
    tris = np.array(quad((-3, -3, 1), (3, -3, 1), (3, 3, 1), (-3, 3, 1)) + quad((-3, -3, 0), (0, -3, 0), (0, 3, 0), (-3, 3, 0)),
                    float)
    mats = [jaxrt.make_material("diffuse", (0.8, 0.5, 0.3)), jaxrt.make_material("diffuse", (0.2, 0.3, 0.6)),
            jaxrt.make_material("diffuse", (0.9, 0.2, 0.1))]
    scene = jaxrt.make_scene(triangles=tris, triangle_material=[0, 0, 1, 1], spheres_center=[(0.05, 0.0, 0.5)],
                             spheres_radius=[0.5], spheres_material=[2], materials=mats, light_position=(0.5, -1.0, -2.0),
                             ambient=(0.3, 0.3, 0.3))
    return scene, jaxrt.make_camera(W, H, position=(0.0, 0.0, -3.0))


SCENE, CAMERA = scene_and_camera()
TRUE = dict(wall=SCENE.materials.albedo[0], light=SCENE.light.position, centre=SCENE.spheres.center[0])


def with_params(p):
    m = SCENE.materials
    return SCENE.replace(materials=m.replace(albedo=m.albedo.at[0].set(p["wall"])),
                         light=jaxrt.PointLight(p["light"], SCENE.light.power),
                         spheres=jaxrt.Spheres(p["centre"][None], SCENE.spheres.radius, SCENE.spheres.material))


def descend(loss_and_grad, start: dict, free: str, steps: int, rate: float, target) -> dict:
    """Adam on parameter ``free`` of ``start`` (the others stay), ``steps`` steps."""
    opt = optax.adam(rate)
    p = dict(start)
    state = opt.init(p[free])
    for i in range(steps):
        _, g = loss_and_grad(p, target, i)
        update, state = opt.update(g[free], state)
        p[free] = optax.apply_updates(p[free], update)
    return p


EDGES = diff.edge_table(SCENE)


def loss(p, target, seed):
    image = diff.render_image(with_params(p), CAMERA, SETTINGS, seed, edges=EDGES, pixel_samples=4, edge_samples=1024)
    return jnp.mean((image - target) ** 2)


_loss_and_grad = jax.jit(jax.value_and_grad(loss))


@pytest.fixture(scope="module")
def target():
    """The true scene's pixel-area image, 16 jittered rays per pixel."""
    return diff.render(SCENE, CAMERA, SETTINGS, 99, edges=EDGES, pixel_samples=16, edge_samples=0)


def test_recovers_the_walls_colour(target):
    # From mid grey to the true (0.8, 0.5, 0.3): the image is linear in the
    # albedo, so Adam's steps (rate 0.05) settle in ~40 steps; 60 leave it
    # within 0.01 (the wall covers ~90 of 256 pixels: no pixel is ambiguous).
    start = dict(TRUE, wall=jnp.asarray([0.4, 0.4, 0.4]))
    got = descend(_loss_and_grad, start, "wall", 60, 0.05, target)
    np.testing.assert_allclose(np.asarray(got["wall"]), np.asarray(TRUE["wall"]), atol=0.01)


def test_recovers_the_lights_position(target):
    # From 0.4 off in x and 0.3 off in y and z: the shading's gradient leads
    # back to within 0.05 world units in 80 steps (rate 0.03; the light is 3
    # units from the wall, so 0.05 is about 1 % of the shading's change over
    # the image).
    start = dict(TRUE, light=TRUE["light"] + jnp.asarray([0.4, 0.3, -0.3]))
    got = descend(_loss_and_grad, start, "light", 80, 0.03, target)
    np.testing.assert_allclose(np.asarray(got["light"]), np.asarray(TRUE["light"]), atol=0.05)


def test_recovers_the_spheres_position_through_its_silhouette(target):
    # From 0.25 right and 0.15 down of the true centre (0.6 of the
    # sphere's radius): the pixel-area image with the silhouette term leads
    # back to within 0.04 world units (0.2 pixels) in 60 Adam steps of rate
    # 0.02; the gradient's noise (1024 edge samples, a new seed each step)
    # leaves the last steps jittering by about 0.01.
    start = dict(TRUE, centre=TRUE["centre"] + jnp.asarray([0.25, 0.15, 0.0]))
    got = descend(_loss_and_grad, start, "centre", 60, 0.02, target)
    np.testing.assert_allclose(np.asarray(got["centre"])[:2], np.asarray(TRUE["centre"])[:2], atol=0.04)
