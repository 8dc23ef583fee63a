"""The bounce loop: what it compiles, its weights, and its two branching modes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import render, render_image
from jaxrt.integrators import Context, whitted
from jaxrt.vec import V3
from jaxrt.shading import surface
from jaxrt.accel import Reference as PlainIntersector
from tests._jaxpr import scopes_of

SIZE = 24


def preset(name, size=SIZE, **changes):
    p = jaxrt.get_preset(name, size, size)
    return p.scene, p.camera, p.settings.replace(**changes)


def primitives(fn, *args, **static):
    jaxpr = jax.make_jaxpr(lambda *a: fn(*a, **static))(*args)

    def walk(j):
        for e in j.eqns:
            yield e.primitive.name
            for p in e.params.values():
                for sub in p if isinstance(p, (tuple, list)) else (p,):
                    inner = getattr(sub, "jaxpr", sub)
                    if hasattr(inner, "eqns"):
                        yield from walk(inner)

    return list(walk(jaxpr.jaxpr))


def test_diffuse_scene_compiles_no_bounce_loop_whatever_max_bounces():
    scene, camera, s = preset("fig14", 8)
    program = lambda **kw: str(jax.make_jaxpr(lambda sc, c: render_image(sc, c, s.replace(**kw)))(scene, camera))  # noqa: E731
    assert program(max_bounces=20) == program(max_bounces=0)
    # (The intersection loops are while loops too, since culling gives them a
    # trip count known only at run time; the bounce loop has its own scope.)
    assert "bounces" not in scopes_of(render_image, scene, camera, settings=s.replace(max_bounces=20))
    assert "triangle_test" in scopes_of(render_image, scene, camera, settings=s.replace(max_bounces=20))


def test_mirror_scene_has_a_loop_but_no_refraction():
    scene, camera, s = preset("fig16", 8)
    assert "while" in primitives(render_image, scene, camera, settings=s)
    assert "bounces" in scopes_of(render_image, scene, camera, settings=s)
    assert "refraction" not in scopes_of(render_image, scene, camera, settings=s)
    scene, camera, s = preset("fig17", 8)
    assert "refraction" in scopes_of(render_image, scene, camera, settings=s)


def test_max_bounces_zero_shows_the_void_in_mirrors():
    scene, camera, s = preset("fig16")
    scene = scene.replace(void=jnp.asarray([0.0, 1.0, 0.0]))  # green void, easy to find
    image = np.asarray(render(scene, camera, s.replace(max_bounces=0)))
    mirror_pixels = np.all(image == [0.0, 1.0, 0.0], axis=-1)
    assert mirror_pixels.mean() > 0.02  # the mirror sphere and block cover a few %
    deeper = np.asarray(render(scene, camera, s.replace(max_bounces=5)))
    assert np.all(deeper == [0.0, 1.0, 0.0], axis=-1).mean() < mirror_pixels.mean()


def _glass_hits(name):
    scene, camera, s = preset(name, 32)
    ids = jnp.arange(32 * 32)
    o, d = jaxrt.primary_rays(camera, (ids % 32) + 0.5, (ids // 32) + 0.5)
    o = jnp.broadcast_to(o, d.shape)
    n = d.shape[0]
    rng = np.random.default_rng(1)
    weight = jnp.asarray(rng.uniform(0, 1, n), jnp.float32)
    paths = whitted.Paths(V3.of(o), V3.of(d), weight, jnp.zeros(n, bool), jnp.ones(n, bool), jnp.zeros(n, jnp.uint32))
    ctx = Context(s, PlainIntersector(), jnp.uint32(0), ids)
    _, refl, refr = whitted.shade(scene, paths.origin, paths.direction, paths.weight, paths.inside, paths.alive,
                                  paths.stream, 0, ctx)
    children = jax.tree.map(lambda a, b: jnp.stack([a, b], 1), refl, refr)
    srf = surface(scene, o, d, PlainIntersector().closest(scene, o, d))
    kind = np.asarray(scene.materials.is_kind("glass_fresnel")[srf.material] & srf.hit)
    return paths, children, kind, scene


@pytest.mark.parametrize("model", ["report", "physical"])
def test_glass_sends_on_exactly_the_energy_it_receives(model):
    paths, children, glass, _ = _glass_hits("fig29")
    assert glass.sum() > 10  # the glass cube and sphere are in view
    w = np.asarray(children.weight)
    assert (w >= 0).all() and (w <= 1).all()
    # eq. 12: T and 1 - T; no absorption on this glass, so the children
    # carry the parent's weight, to float32 rounding of T + (1 - T).
    np.testing.assert_allclose(w[glass].sum(1), np.asarray(paths.weight)[glass], rtol=1e-6)


def test_smoked_glass_loses_five_percent_on_entering():
    scene, camera, s = preset("fig17_smoked", 32)
    clear, _, _ = preset("fig17", 32)
    a = np.asarray(render(scene, camera, s))
    b = np.asarray(render(clear, camera, s))
    through_glass = np.abs(a - b).max(-1) > 1e-6
    assert through_glass.mean() > 0.02
    ratio = a[through_glass].sum() / b[through_glass].sum()
    assert 0.85 < ratio < 1.0  # 5 % per entry; a ray may enter more than once


@pytest.mark.parametrize("name", ["fig16", "fig29"])
def test_compaction_and_early_exit_do_not_change_the_image(name):
    scene, camera, s = preset(name)
    reference = np.asarray(render(scene, camera, s.replace(compact=0, early_exit=False)))
    for changes in (dict(compact=256), dict(compact=7), dict(early_exit=True, compact=0)):
        image = np.asarray(render(scene, camera, s.replace(**changes)))
        # The same arithmetic per ray in different batch shapes: XLA may
        # contract a multiply-add differently, so allow a few float32 ulps.
        np.testing.assert_allclose(image, reference, atol=1e-5, err_msg=str(changes))


def test_tree_with_more_slots_converges():
    scene, camera, s = preset("fig29", 16)
    images = {k: np.asarray(render(scene, camera, s.replace(slots=k))) for k in (1, 4, 16, 64)}
    err = {k: np.abs(images[k] - images[64]).mean() for k in (1, 4, 16)}
    assert err[1] > err[4] > err[16]
    assert err[16] < 1e-3


def test_stochastic_mean_converges_to_the_tree_like_one_over_sqrt_spp():
    scene, camera, s = preset("fig29", 16)
    exact = np.asarray(render(scene, camera, s.replace(slots=64)))
    errors = {}
    for spp in (16, 256):
        runs = [np.asarray(render(scene, camera, s.replace(branching="stochastic", spp=spp), seed)) for seed in range(3)]
        errors[spp] = np.mean([np.sqrt(np.mean((r - exact) ** 2)) for r in runs])
    # 16x the samples: RMSE / 4 for an unbiased estimator. Loosely (3 seeds,
    # a few hundred noisy pixels): between 2.5x and 6x.
    assert 2.5 < errors[16] / errors[256] < 6.0, errors


def test_stochastic_is_deterministic_and_independent_of_chunking():
    scene, camera, s = preset("fig29")
    s = s.replace(branching="stochastic", spp=4)
    a = np.asarray(render(scene, camera, s, 7))
    b = np.asarray(render(scene, camera, s.replace(chunk_size=100), 7))
    c = np.asarray(render(scene, camera, s, 8))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0  # another seed, other branch choices


def test_min_weight_cut_changes_little_and_stats_show_depth():
    scene, camera, s = preset("fig29")
    ids = jnp.arange(SIZE * SIZE)
    o, d = jaxrt.primary_rays(camera, (ids % SIZE) + 0.5, (ids // SIZE) + 0.5)
    run = jax.jit(lambda sc, st: jaxrt.render_pixels(sc, camera, st.replace(kernel="plain"), ids, 0,
                                                     return_stats=True), static_argnums=1)
    full, stats_full = run(scene, s.replace(min_weight=0.0))
    cut, stats_cut = run(scene, s.replace(min_weight=1e-2))
    assert int(stats_full.depth.max()) > 2  # glass and mirrors bounce
    assert int(stats_cut.segments.sum()) < int(stats_full.segments.sum())
    # Each dropped ray carried < 1e-2 of its pixel and at most ~slots of them
    # are dropped per pixel per depth; the mean error stays well below that.
    assert np.abs(np.asarray(full) - np.asarray(cut)).mean() < 1e-2
