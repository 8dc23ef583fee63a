"""Stochastic progressive photon mapping (jaxrt/integrators/photon.py) against analytic answers.

Two tiny scenes, each one compiled pass (the photon pass's program is the
cost): a diffuse plane lit by a point light and by its image in a plane
mirror (the caustic: every photon stored there bounced off the mirror), and
the integrating sphere of tests/test_path.py. Tolerances come from the
photon counts the estimates rest on (Poisson noise, relative ``1 / sqrt(N)``).
"""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt.camera import camera_rays
from jaxrt.integrators import photon
from jaxrt.parallel import make_mesh
from jaxrt.progressive import progressive
from jaxrt.scene import make_material, make_scene
from jaxrt.settings import Settings, SettingsError

RHO, POWER = 0.8, 10.0
ZF, ZL, ZM, ZC = 2.0, 1.5, 1.4, 1.8  # floor, light, mirror and camera planes (the camera looks +z)
W = 16
#: max_depth=2: photons of at most two segments (light, mirror, floor), so the photon term is the
#: caustic alone; the camera's floor hit is its visible point, lit directly by next-event estimation.
MIRROR = Settings(integrator="photon", model="physical", photons=1 << 14, photon_passes=16,
                  photon_radius=0.03, max_depth=2, chunk_size=64)


def quad(z, s=10.0):
    a, b, c, d = [-s, -s, z], [s, -s, z], [s, s, z], [-s, s, z]
    return [[a, b, c], [a, c, d]]


def mirror_scene():
    return make_scene(triangles=quad(ZF) + quad(ZM), triangle_material=[0, 0, 1, 1],
                      materials=[make_material("diffuse", (RHO,) * 3), make_material("mirror")],
                      light_position=(0, 0, ZL), light_power=(POWER,) * 3)


def mirror_camera():
    return jaxrt.make_camera(W, W, position=(0.0, 0.0, ZC), focal=W / 4)


def floor_points(n=8):
    """Float64 floor points of an ``n x n`` grid of positions in each pixel: ``(W, W, n*n)`` of r^2."""
    ys, xs = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n, indexing="ij")
    px = (np.arange(W)[None, :, None, None] + xs[None, None]).repeat(W, 0)
    py = (np.arange(W)[:, None, None, None] + ys[None, None]).repeat(W, 1)
    _, d = camera_rays(mirror_camera(), jnp.asarray(px.ravel(), jnp.float32), jnp.asarray(py.ravel(), jnp.float32))
    d = np.stack([np.asarray(c, np.float64) for c in d], -1)
    x = d * ((ZF - ZC) / d[:, 2])[:, None]
    return (x[:, 0] ** 2 + x[:, 1] ** 2).reshape(W, W, n * n), x


I = POWER / (4 * np.pi)
H_DIRECT = ZF - ZL
H_IMAGE = 2 * (ZF - ZM) - (ZF - ZL)  # the light's mirror image, seen from the floor


def irradiance(h, r2):
    """A point source of intensity I at height h over a plane: E = I cos / d^2 = I h / d^3."""
    return I * h / (r2 + h * h) ** 1.5


@pytest.fixture(scope="module")
def references():
    r2, _ = floor_points()
    # Lambert: L = rho / pi E, averaged over each pixel (the box filter)
    direct = (RHO / np.pi * irradiance(H_DIRECT, r2)).mean(-1)
    caustic = (RHO / np.pi * irradiance(H_IMAGE, r2)).mean(-1)
    return direct, caustic


@pytest.fixture(scope="module")
def small_radius():
    out = list(photon.passes(mirror_scene(), mirror_camera(), MIRROR, seed=0))
    return out[-1]


def test_caustic_of_a_plane_mirror_is_the_image_lights_irradiance(small_radius, references):
    k, image, state = small_radius
    direct, caustic = references
    photon_term = image[..., 0] - direct
    n_total = float(np.sum(state.count))  # effective photons behind the estimate (alpha-discounted)
    # The image mean of the photon term: r stays below 0.03 against a caustic that changes over
    # H_IMAGE = 0.7 (a disk bias of ~0.75 (r / 0.7)^2 < 0.2 %), so the error is the Poisson noise
    # of the photons found, relative 1 / sqrt(n_total) for the mean: 4 of those.
    assert abs(photon_term.mean() / caustic.mean() - 1) < 4 / np.sqrt(n_total), (photon_term.mean(), caustic.mean())
    # Each pixel's own noise is that of its own count (disks smaller than a pixel's footprint):
    # its spread matches 1 / sqrt(N) within 50 % (256 pixels estimate a spread to ~5 %).
    spread = np.std(photon_term / caustic - 1)
    expected = np.sqrt(np.mean(1.0 / state.count))
    assert 0.5 * expected < spread < 1.5 * expected, (spread, expected)
    # the colour channels carry the same (white) photons
    np.testing.assert_allclose(image[..., 1], image[..., 0], rtol=1e-6)
    # the radius shrank as Hachisuka and Jensen's update says: r^2 N-ratio, never growing
    assert np.all(np.asarray(state.radius) <= 0.03 + 1e-7) and np.mean(state.radius) < 0.03 * 0.8


def test_bias_falls_as_the_radius_shrinks(references):
    # A large first radius (0.4 against a caustic of scale 0.7) blurs the peak under the light:
    # after one pass the centre reads the disk average of the irradiance. Passes shrink r and
    # the estimate moves towards the point value.
    direct, caustic = references
    r0 = 0.4
    _, x = floor_points()
    centre = (slice(6, 10), slice(6, 10))
    # the disk average of the caustic around each floor point, by a 64-point polar quadrature
    rr, th = np.meshgrid(np.sqrt((np.arange(16) + 0.5) / 16) * r0, 2 * np.pi * (np.arange(32) + 0.5) / 32)
    q = x[:, None, :2] + np.stack([rr.ravel() * np.cos(th.ravel()), rr.ravel() * np.sin(th.ravel())], -1)[None]
    blurred = (RHO / np.pi * irradiance(H_IMAGE, (q**2).sum(-1))).mean(-1).reshape(W, W, -1).mean(-1)
    predicted = blurred[centre].mean() / caustic[centre].mean() - 1  # about -20 %
    errors = {}
    for k, image, state in photon.passes(mirror_scene(), mirror_camera(), MIRROR, seed=1, radius=r0):
        if k in (1, 16):
            errors[k] = (image[..., 0] - direct)[centre].mean() / caustic[centre].mean() - 1
            counts = np.asarray(state.count).reshape(W, W)[centre]
            if k == 1:
                # the first pass is the plain disk estimate: its bias within the noise of the
                # ~1000 photons each central disk holds (relative 1 / sqrt(16 * N) for 16 pixels
                # whose disks overlap: bounded by one pixel's 1 / sqrt(N)), 4 of those
                noise = 1 / np.sqrt(counts.mean() / MIRROR.photon_alpha)
                assert abs(errors[1] - predicted) < 4 * noise, (errors[1], predicted, noise)
            shrink = float(np.mean(np.asarray(state.radius).reshape(W, W)[centre] ** 2)) / r0**2
    assert predicted < -0.1
    # The disk bias goes as r^2; after 16 passes r^2 fell to `shrink` (~0.4) of r0^2, but tau still
    # holds the early passes' blurred photons (rescaled, not removed), so the bias falls more
    # slowly than r^2: below 3/4 of the first pass's predicted bias (which is 5 noise units off).
    assert shrink < 0.6, shrink
    assert abs(errors[16]) < 0.75 * abs(predicted), (errors, predicted)


def test_render_matches_the_image_passes_for_any_chunking(small_radius):
    # jaxrt.render runs the passes chunk by chunk (64 pixels, 4 chunks, each its own photon
    # maps, the same photons); the image-wide passes use cells of the largest current radius
    # instead of the initial one, so only the summation order differs: float32 rounding.
    _, image, _ = small_radius
    rendered = np.asarray(jaxrt.render(mirror_scene(), mirror_camera(), MIRROR))
    np.testing.assert_allclose(rendered, image, rtol=2e-5, atol=1e-7)


def test_progressive_runs_the_photon_passes_with_its_bounds(small_radius):
    # jaxrt.progressive with the photon integrator: `spp` counts passes and each image is the
    # estimate so far: the same compiled pass and the same numbers as photon.passes (bit for bit).
    _, image, _ = small_radius
    seen = []
    out = list(progressive(mirror_scene(), mirror_camera(), MIRROR, seed=0, spp=16, callback=seen.append))
    assert [p.passes for p in out] == list(range(1, 17)) and [p.samples for p in out] == list(range(1, 17))
    assert len(seen) == 16
    np.testing.assert_array_equal(out[-1].image, image)
    # a time budget ends after the pass that crosses it (here the first), unbounded otherwise
    assert [p.passes for p in progressive(mirror_scene(), mirror_camera(), MIRROR, seed=0, seconds=1e-9)] == [1]
    with pytest.raises(jaxrt.scene.SceneError, match="photon mapper's only"):
        next(progressive(mirror_scene(), mirror_camera(), MIRROR.replace(integrator="path"), mesh=make_mesh(1)))


def test_one_and_two_devices_give_the_same_image(small_radius):
    # Two devices trace half the photons each and exchange them (the map is the one device's,
    # in photon order), then run half the pixels each. XLA compiles the partitioned program
    # apart from the one-device one and may contract multiply-adds differently, so float32
    # rounding is allowed (measured: bit-identical). Two passes: the second uses the
    # first's shrunken radii, so the state carried between passes is checked too.
    scene, camera = mirror_scene(), mirror_camera()
    one = list(photon.passes(scene, camera, MIRROR, seed=0, count=2))
    two = list(photon.passes(scene, camera, MIRROR, seed=0, count=2, mesh=make_mesh(2)))
    for (_, a, sa), (_, b, sb) in zip(one, two):
        np.testing.assert_allclose(b, a, rtol=2e-6, atol=1e-9)
        np.testing.assert_allclose(np.asarray(sb.count), np.asarray(sa.count), rtol=2e-6)
        np.testing.assert_allclose(np.asarray(sb.radius), np.asarray(sa.radius), rtol=2e-6)
    assert float(np.asarray(one[-1][2].count).min()) > 0  # photons reached every pixel: a real check


# --------------------------------------------------------------------------
# The integrating sphere: indirect light carried by photons
# --------------------------------------------------------------------------

F_RHO, F_POWER, F_R = 0.5, 10.0, 0.5
F_DIRECT = F_RHO * F_POWER / (4 * np.pi**2)  # rho / pi E of a Lambertian sphere around the light
#: max_depth=4: photon paths light, 3 bounces; camera chains of at most 4 vertices.
FURNACE = Settings(integrator="photon", model="physical", photons=1 << 14, photon_passes=8,
                   photon_radius=0.3, max_depth=4)


def test_integrating_sphere_photon_term_is_the_truncated_series():
    # A semi-specular sphere (report eq. 13: r of Lambert's rho / pi plus 1 - r of a mirror)
    # around a point light. Everything is symmetric about the centre, so each generation of
    # photons lands uniformly, and a bounce keeps q = r rho + (1 - r) of the flux (the mirror
    # keeps all of it): the photon irradiance is E (q + q^2 + q^3) with D = 4. A camera chain
    # goes on through the mirror lobe with probability 1 - r and its visible point is made
    # with probability r, where the photon term divided by that chance (Material.smooth_share)
    # is rho / pi E_photons, the direct light r rho / pi E at each vertex: both in expectation
    # rho / pi E (...) (1 - (1 - r)^D). Without the division the photon term falls to r of it.
    scene = make_scene(spheres_center=[[0.0, 0.0, 0.0]], spheres_radius=[1.0], spheres_material=[0],
                       materials=[make_material("semi_specular", (F_RHO,) * 3, reflectance=F_R)],
                       light_position=(0, 0, 0), light_power=(F_POWER,) * 3)
    camera = jaxrt.make_camera(16, 16, position=(0.3, 0.1, -0.2))
    *_, (k, image, state) = photon.passes(scene, camera, FURNACE, seed=2)
    q, chain = F_R * F_RHO + 1 - F_R, 1 - (1 - F_R) ** 4
    direct, indirect = F_DIRECT * chain, F_DIRECT * chain * (q + q**2 + q**3)
    # On a sphere the photons within chord distance r cover a cap of area exactly pi r^2 and the
    # irradiance is uniform, so the estimate has no radius bias. Its noise: the photons found
    # (Poisson, the disks overlap, so bounded by one pixel's 1 / sqrt(N)) and the visible points'
    # lobe choices (the spread of the per-pixel photon terms over sqrt(256 pixels)); 4 of those.
    per_pixel = image[..., 0].ravel() - np.asarray(state.direct.x) / k
    noise = 1 / np.sqrt(np.mean(state.count)) + np.std(per_pixel) / np.sqrt(per_pixel.size) / indirect
    assert abs(per_pixel.mean() / indirect - 1) < 4 * noise, (per_pixel.mean(), indirect, noise)
    # the direct part: r rho / pi E at each vertex of the chain, whose length is random (a
    # vertex continues with probability 1 - r): its mean over 256 pixels x 8 passes within 4
    # standard errors of those 2048 chains
    d = np.asarray(state.direct.x) / k
    assert abs(d.mean() - direct) < 4 * np.std(d) / np.sqrt(d.size) + 1e-6, (d.mean(), direct)
    vertices = np.asarray(state.direct.x) / (F_DIRECT * F_R)  # each vertex adds exactly r rho / pi E
    np.testing.assert_allclose(vertices, np.round(vertices), atol=1e-3 * k)  # float32 sums of k passes


def test_photon_settings_are_checked():
    with pytest.raises(SettingsError, match="photon_alpha"):
        Settings(photon_alpha=1.0)
    with pytest.raises(SettingsError, match="photons"):
        Settings(photons=3)
    with pytest.raises(SettingsError, match="photon_radius"):
        Settings(photon_radius=-1.0)
    with pytest.raises(jaxrt.scene.SceneError, match="model='physical'"):
        jaxrt.render(mirror_scene(), mirror_camera(), MIRROR.replace(model="report"))


# --------------------------------------------------------------------------
# Energy: a glass sphere's caustic carries the power the sphere intercepts
# --------------------------------------------------------------------------


def test_glass_sphere_caustic_carries_the_intercepted_power():
    import jax

    from jaxrt import emitters
    from jaxrt.accel import make_intersector
    from jaxrt.shading import hit_table

    # A point light at distance D = 2R from a sphere of non-absorbing glass (refraction only;
    # in a sphere the inner angle is the same at both surfaces, so no ray reflects totally),
    # a nearly black floor under it. The sphere subtends the cone sin(a) = R / D; it intercepts
    # P (1 - cos a) / 2, and all of it leaves downward (deviation < 100 degrees) onto the floor,
    # where the photons of two refractions are stored (their first hit is the sphere).
    R, D = 0.25, 0.5
    scene = make_scene(triangles=quad(ZF), triangle_material=[0, 0], spheres_center=[[0.0, 0.0, 1.0 + D]],
                       spheres_radius=[R], spheres_material=[1],
                       materials=[make_material("diffuse", (0.01,) * 3), make_material("glass", ior=1.5)],
                       light_position=(0, 0, 1.0), light_power=(POWER,) * 3)
    settings = Settings(integrator="photon", model="physical", photons=1 << 15, max_depth=3)

    @jax.jit
    def trace(scene):
        table = hit_table(scene)
        intersector = make_intersector(settings.kernel, settings.method, scene)
        return photon.trace_photons(scene, settings, intersector, table, emitters.light_table(scene, table),
                                    np.uint32(5), np.uint32(0))

    pos, _, flux, stored = trace(scene)
    stored = np.asarray(stored)
    power = float(np.asarray(flux.x)[stored].sum()) / settings.photons
    f = (1 - np.sqrt(1 - (R / D) ** 2)) / 2
    # each photon carries P; n f of n reach the sphere (binomial): relative sd sqrt((1 - f) / (n f)),
    # about 2 % here; 4 of those
    tol = 4 * np.sqrt((1 - f) / (settings.photons * f))
    assert abs(power / (POWER * f) - 1) < tol, (power, POWER * f, tol)
    # and every stored photon lies on the floor (the glass stores none: it has no non-delta part)
    assert np.allclose(np.asarray(pos.z)[stored], ZF, atol=1e-4)
