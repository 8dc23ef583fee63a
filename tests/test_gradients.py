"""Gradients (issue 17): reverse mode against central finite differences, in float64.

The suite renders in float32; these tests enter ``jax.enable_x64(True)`` for
their own module only (a fixture) and build their scenes in float64, so the
finite differences can use small steps. The closest-hit *search* stays in
float32 (:class:`jaxrt.diff.Differentiable` detaches it); what is
differentiated, the winner's distance and everything shaded from it, is
float64. Each test compiles one value-and-gradient program (the finite
differences reuse its value), on 16x16 images and the ``plain`` intersector
(the cheapest to compile); the visibility test adds the forward program of
its converged reference.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import diff

W = H = 16


@pytest.fixture(autouse=True, scope="module")
def x64():
    with jax.enable_x64(True):
        yield


def f64(tree):
    """Every floating leaf of ``tree`` in float64."""
    return jax.tree.map(lambda a: a.astype(jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree)


def quad(a, b, c, d):
    return [[a, b, c], [a, c, d]]


def small_scene(x64: bool = True):
    """A floor, a back wall, a diffuse and a glass sphere, a point light: every smooth parameter kind
    (float64 unless ``x64=False``)."""
    tris = np.array(quad((-1, 1, 1), (1, 1, 1), (1, -1, 1), (-1, -1, 1)) + quad((-1, 1, -1), (1, 1, -1), (1, 1, 1), (-1, 1, 1)),
                    float)
    mats = [jaxrt.make_material("diffuse", (0.7, 0.6, 0.5)), jaxrt.make_material("diffuse", (0.3, 0.6, 0.4)),
            jaxrt.make_material("diffuse", (0.8, 0.2, 0.2)), jaxrt.make_material("glass", (1, 1, 1), ior=1.5)]
    scene = jaxrt.make_scene(triangles=tris, triangle_material=[0, 0, 1, 1],
                             spheres_center=[(-0.4, 0.6, 0.3), (0.35, 0.5, -0.1)], spheres_radius=[0.4, 0.45],
                             spheres_material=[2, 3], materials=mats, light_position=(0.2, -0.6, -0.5),
                             ambient=(0.2, 0.2, 0.2))
    camera = jaxrt.make_camera(W, H, position=(0.0, 0.0, -3.0))
    return (f64(scene), f64(camera)) if x64 else (scene, camera)


def parameters(scene, camera):
    return dict(albedo=scene.materials.albedo, ior=scene.materials.ior, light_position=scene.light.position,
                light_power=scene.light.power, centre=scene.spheres.center, camera_position=camera.position,
                focal=camera.focal)


def apply(scene, camera, p):
    scene = scene.replace(materials=scene.materials.replace(albedo=p["albedo"], ior=p["ior"]),
                          light=jaxrt.PointLight(p["light_position"], p["light_power"]),
                          spheres=jaxrt.Spheres(p["centre"], scene.spheres.radius, scene.spheres.material))
    camera = jaxrt.Camera(p["camera_position"], camera.rotation, p["focal"], camera.width, camera.height)
    return scene, camera


#: Central-difference step. Its truncation error is ``h^2 |f'''| / 6``, about
#: 1e-12 relative here; its rounding error ``eps |f| / h`` with float64's
#: ``eps = 2.2e-16`` and ``|f|`` ~ 300 is ~1e-7. So AD and FD agree to about 1e-7
#: in absolute terms; 1e-6 relative plus 1e-6 absolute leaves a margin of ten.
STEP = 1e-6


def check_against_differences(loss, params, entries):
    both = jax.jit(jax.value_and_grad(loss))  # one program: the differences use its value
    grad = both(params)[1]
    value = lambda p: both(p)[0]  # noqa: E731
    checked = 0
    for name, index in entries:
        base = np.asarray(params[name], np.float64)
        e = np.zeros_like(base)
        e[index] = STEP
        plus, minus = dict(params, **{name: jnp.asarray(base + e)}), dict(params, **{name: jnp.asarray(base - e)})
        fd = float(value(plus) - value(minus)) / (2 * STEP)
        ad = float(np.asarray(grad[name])[index])
        assert abs(ad - fd) <= 1e-6 * abs(fd) + 1e-6, (name, index, ad, fd)
        checked += abs(fd) > 1e-3  # a real dependence, not 0 == 0
    return checked


@pytest.mark.parametrize("integrator", ["direct", "whitted"])
def test_gradients_of_smooth_parameters_match_central_differences(integrator):
    scene, camera = small_scene()
    settings = jaxrt.Settings(integrator=integrator, gradients="interior", max_bounces=4, kernel="plain")
    weight = jnp.linspace(0.5, 1.5, W * H * 3).reshape(H, W, 3)  # every pixel and channel its own weight

    def loss(p):
        s, c = apply(scene, camera, p)
        return jnp.sum(jaxrt.render_image(s, c, settings) * weight)

    entries = [("albedo", (0, 0)), ("albedo", (1, 1)), ("albedo", (2, 2)), ("light_position", (0,)),
               ("light_position", (1,)), ("light_position", (2,)), ("light_power", (1,)), ("centre", (0, 0)),
               ("centre", (0, 1)), ("camera_position", (0,)), ("camera_position", (2,)), ("focal", ())]
    if integrator == "whitted":  # through the glass sphere: refraction directions and the sphere it bends around
        entries += [("ior", (3,)), ("centre", (1, 0)), ("centre", (1, 2))]
    params = parameters(scene, camera)
    assert check_against_differences(loss, params, entries) == len(entries)


def test_path_gradients_of_smooth_parameters_match_central_differences():
    """The path tracer's estimate for fixed random numbers is a smooth function of the
    parameters: each sample's numbers are keyed by (seed, pixel, sample, dimension), not by
    the scene, so sampled directions move smoothly with the normals. Russian roulette (a
    step in the throughput) is kept out with ``rr_depth`` beyond ``max_depth``;
    ``early_exit=False`` and ``compact=0`` give the fixed trip count reverse mode needs.
    Diffuse surfaces only: a rough metal triples this program's compile; roughness is
    checked at the BSDF below."""
    scene, camera = small_scene()
    scene = scene.replace(materials=scene.materials.replace(kinds=("diffuse",) * 4))  # the glass sphere: diffuse
    settings = jaxrt.Settings(integrator="path", model="physical", gradients="interior", max_depth=3,
                              rr_depth=100, early_exit=False, compact=0, spp=1, kernel="plain")
    weight = jnp.linspace(0.5, 1.5, W * H * 3).reshape(H, W, 3)

    def loss(p):
        s, c = apply(scene, camera, p)
        return jnp.sum(jaxrt.render_image(s, c, settings) * weight)

    entries = [("albedo", (0, 0)), ("albedo", (1, 1)), ("albedo", (3, 2)), ("light_position", (0,)),
               ("light_position", (2,)), ("light_power", (1,)), ("centre", (0, 0)), ("centre", (1, 0)),
               ("camera_position", (0,)), ("focal", ())]
    assert check_against_differences(loss, parameters(scene, camera), entries) == len(entries)


@pytest.mark.parametrize("kind, params", [("rough_conductor", dict(metal="gold")),
                                          ("rough_dielectric", dict(ior=1.5))])
def test_roughness_gradients_of_sampling_and_eval_match_central_differences(kind, params):
    """d/d alpha of a rough BSDF's sampled weight and direction (fixed random numbers) and of
    ``eval``, in float64, over directions from normal incidence (where the visible-normal
    sampler's frame is degenerate) to grazing: finite everywhere (a sqrt at 0 gave NaN) and
    equal to central differences."""
    from jaxrt import materials, optics
    from jaxrt.shading import Surface
    from jaxrt.vec import V3, face_forward

    m = materials.get(kind)
    regular = 64
    theta = np.linspace(0.0, np.radians(85.0), regular)
    # Then two lanes a bounce loop also passes: a dead lane's zero direction and one parallel
    # to the surface. Their values are masked downstream, but a NaN in their gradient is not
    # (0 * NaN): it made d(image)/d(alpha) NaN through the path integrator.
    dirs = np.concatenate([np.stack([-np.sin(theta), 0 * theta, -np.cos(theta)], 1), [[0, 0, 0], [-1, 0, 0]]])
    n_dirs = len(dirs)
    d = V3(*(jnp.asarray(dirs[:, k]) for k in range(3)))  # towards the plane
    u = jax.random.uniform(jax.random.key(1), (3, n_dirs), jnp.float64)
    w = np.stack([np.sin(theta[::-1]) * 0.6, np.sin(theta[::-1]) * 0.3, np.cos(theta[::-1])], 1)
    w = np.concatenate([w / np.linalg.norm(w, axis=1, keepdims=True), [[0, 0, 1], [0, 0, 1]]])
    wi = V3(*(jnp.asarray(w[:, k]) for k in range(3)))
    base = f64(jaxrt.make_scene(triangles=[[[0, 0, 0], [1, 0, 0], [0, 1, 0]]],
                                materials=[jaxrt.make_material(kind, alpha=0.3, **params)]).materials)

    def outputs(alpha):
        table = jnp.concatenate([jnp.zeros((1, 6)), base.replace(alpha=alpha).param_table()], 1)
        z, one = jnp.zeros(n_dirs), jnp.ones(n_dirs)
        nrm = V3(z, z, one)
        srf = Surface(V3(z, z, z), face_forward(nrm, d), nrm, jnp.zeros(n_dirs, jnp.int32), jnp.ones(n_dirs, bool),
                      one, one, jnp.zeros(n_dirs, jnp.int32), table)
        refraction = optics.refraction(d, nrm, srf.param("ior")) if m.refracts else None
        it = materials.Interaction(srf, d, "physical", refraction, None)
        s = m.sample(it, u[0], u[1], u[2])
        return jnp.concatenate([s.weight.stack(), s.direction.stack(), m.eval(it, wi).stack()], axis=-1)  # (N, 9)

    alpha = base.params["alpha"]
    rev = np.asarray(jax.jit(jax.jacrev(outputs))(alpha))[..., 0]
    assert np.isfinite(rev).all()
    rev = rev[:regular]
    h = 1e-6
    fd = (np.asarray(outputs(alpha.at[0].add(h))) - np.asarray(outputs(alpha.at[0].add(-h))))[:regular] / (2 * h)
    # Rounding of the difference: eps |f| / h ~ 2e-16 * 10 / 1e-6 = 2e-9; truncation h^2 f''' ~ 1e-12.
    # A sampled lobe (reflect or refract) could switch between +-h only where u sits within
    # ~1e-6 of the Fresnel threshold, which these 64 draws do not.
    np.testing.assert_allclose(rev, fd, rtol=1e-5, atol=1e-6)
    assert np.abs(fd).max() > 0.1  # roughness matters to these numbers


def test_forward_image_is_unchanged_by_the_gradient_setting():
    # The interior setting re-evaluates the same hits in the rays' precision:
    # in float32 the image differs only by rounding of t (the packed search
    # truncates t by < 2**-15 relative, see accel.brute): 1e-4 of a pixel value.
    with jax.enable_x64(False):
        scene, camera = small_scene(x64=False)
        settings = jaxrt.Settings(integrator="direct", kernel="plain")
        plain = np.asarray(jaxrt.render(scene, camera, settings))
        interior = np.asarray(jaxrt.render(scene, camera, settings.replace(gradients="interior")))
    np.testing.assert_allclose(interior, plain, rtol=1e-4, atol=1e-4)
    assert plain.max() > 0.1


# --------------------------------------------------------------------------
# Through visibility: a sphere behind a wall's edge
# --------------------------------------------------------------------------


def occluded_sphere():
    """A red sphere straddling the right edge of a blue panel in front of a white wall."""
    tris = np.array(quad((-3, -3, 1), (3, -3, 1), (3, 3, 1), (-3, 3, 1)) + quad((-3, -3, 0), (0, -3, 0), (0, 3, 0), (-3, 3, 0)),
                    float)
    mats = [jaxrt.make_material("diffuse", (0.8, 0.8, 0.8)), jaxrt.make_material("diffuse", (0.2, 0.3, 0.6)),
            jaxrt.make_material("diffuse", (0.9, 0.2, 0.1))]
    scene = jaxrt.make_scene(triangles=tris, triangle_material=[0, 0, 1, 1], spheres_center=[(0.05, 0.0, 0.5)],
                             spheres_radius=[0.5], spheres_material=[2], materials=mats, light_position=(0.5, -1, -2),
                             ambient=(0.3, 0.3, 0.3))
    return f64(scene), f64(jaxrt.make_camera(W, H, position=(0.0, 0.0, -3.0)))


def test_sphere_centre_gradient_through_its_silhouette_matches_a_converged_difference():
    scene, camera = occluded_sphere()
    edges = diff.edge_table(scene)
    settings = jaxrt.Settings(integrator="direct", shadows=False, kernel="plain")  # shadows: see docs/gradients.md
    ramp = jnp.broadcast_to(jnp.linspace(0.0, 1.0, W)[None, :, None], (H, W, 3))  # weights the sphere's x position

    def with_centre(c):
        return scene.replace(spheres=jaxrt.Spheres(c, scene.spheres.radius, scene.spheres.material))

    def parts(c, seed):
        s = with_centre(c)
        settings_i = settings.replace(gradients="interior")
        interior = jnp.sum(diff.pixel_area_image(s, camera, settings_i, seed, 16) * ramp)
        boundary = jnp.sum(diff.boundary_image(s, camera, settings_i, seed, edges, 16384) * ramp)
        return jnp.stack([interior, boundary])

    c0 = scene.spheres.center
    jac = jax.jit(jax.jacrev(parts))(c0, 0)[:, 0]  # (2 parts, 3 axes)
    interior, total = np.asarray(jac[0]), np.asarray(jac[0] + jac[1])

    value = jax.jit(lambda c, seed: jnp.sum(diff.pixel_area_image(with_centre(c), camera, settings, seed, 1024) * ramp))
    h = 0.01
    fd = np.array([float(value(c0.at[0, k].add(h), 1) - value(c0.at[0, k].add(-h), 1)) / (2 * h) for k in range(3)])
    # Plain autodiff (the interior term) misses the silhouette's move: here it
    # even has the wrong sign along x.
    assert np.sign(interior[0]) != np.sign(fd[0]) and abs(fd[0]) > 3
    # Edge sampling: the boundary term's estimate with 16384 silhouette samples
    # has a standard deviation of about 0.4 along x and 0.3 along y (measured over
    # 8 seeds); the reference (1024 jittered rays per pixel, +-0.01 world units,
    # about 0.05 pixels of motion) moves by about 0.1 between seeds and steps. 1.5 is 3.5 sigma.
    np.testing.assert_allclose(total, fd, atol=1.5)


def test_edge_table_keeps_each_outline_once_and_drops_flat_diagonals():
    scene, _ = occluded_sphere()
    edges = diff.edge_table(scene)
    # Two quads of two triangles each: 4 outline edges per quad, the shared
    # diagonal of each (coplanar, one material) left out.
    assert edges.a.shape == (8,)
    pts = np.asarray(scene.triangles.points)
    lengths = sorted(np.round(np.linalg.norm(pts[np.asarray(edges.a)] - pts[np.asarray(edges.b)], axis=1), 6))
    assert lengths == [3.0, 3.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0]  # the panel is 3 x 6, the wall 6 x 6


def test_edge_table_and_settings_refuse_bad_input_with_the_field():
    scene, _ = occluded_sphere()
    with pytest.raises(jaxrt.SceneError, match="edges: the scene is traced"):
        jax.jit(lambda s: diff.edge_table(s).a)(scene)
    with pytest.raises(jaxrt.SettingsError, match="gradients"):
        jaxrt.Settings(gradients="edges")
