"""aov.py: depth, normal, albedo and position of the camera rays, against the one-ray reference."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import geometry
from jaxrt.aov import AOVS, render_aovs
from jaxrt.camera import primary_rays

# Its tests share module-scoped fixtures: pytest-xdist (--dist loadgroup) keeps them on one worker.
pytestmark = pytest.mark.xdist_group("aov")

W = H = 16

#: The fast kernel packs t with the primitive id into one int32: t is up to
#: 2**-(23 - k) relative short, k = 5 id bits for the box's 30 triangles.
T_RTOL = 2.0**-18


@pytest.fixture(scope="module")
def cornell():
    p = jaxrt.get_preset("cornell", W, H)
    return p, render_aovs(p.scene, p.camera, AOVS)


@pytest.fixture(scope="module")
def reference(cornell):
    """Closest hit of every pixel-centre ray with the readable one-ray functions."""
    p, _ = cornell
    ids = jnp.arange(W * H)
    o, d = primary_rays(p.camera, (ids % W).astype(jnp.float32) + 0.5, (ids // W).astype(jnp.float32) + 0.5)
    hit = jax.vmap(lambda dd: geometry.closest_hit(p.scene, o, dd))(d)
    return np.asarray(o, np.float64), np.asarray(d, np.float64), np.asarray(hit.t), np.asarray(hit.prim)


def test_shapes_and_types(cornell):
    _, a = cornell
    assert list(a) == list(AOVS)
    assert a["depth"].shape == (H, W) and all(a[k].shape == (H, W, 3) for k in AOVS[1:])
    assert all(v.dtype == np.float32 for v in a.values())


def test_centre_depth_is_the_distance_to_the_back_wall(cornell, reference):
    _, a = cornell
    o, d, t, prim = reference
    k = 8 * W + 8  # pixel (8, 8): just right of and below the image centre
    # The camera at z = -3 looks along +z at the back wall z = +1 (a plane 4 units away).
    np.testing.assert_allclose(t[k], 4.0 / d[k, 2], rtol=1e-6)  # float32 ray, float32 hit: a few ulps
    np.testing.assert_allclose(a["depth"][8, 8], 4.0 / d[k, 2], rtol=T_RTOL)
    np.testing.assert_allclose(a["position"][8, 8, 2], 1.0, atol=4.0 * T_RTOL)
    np.testing.assert_allclose(a["normal"][8, 8], [0.0, 0.0, -1.0], atol=1e-7)  # facing the camera


def test_every_pixel_agrees_with_the_reference(cornell, reference):
    p, a = cornell
    o, d, t, prim = reference
    assert np.isfinite(t).all()  # the box fills the frame
    np.testing.assert_allclose(a["depth"].reshape(-1), t, rtol=T_RTOL)
    np.testing.assert_allclose(a["position"].reshape(-1, 3), o + t[:, None] * d, atol=4 * T_RTOL * t.max())
    # Albedo is the material colour of the primitive hit; the box's walls have
    # distinct colours (red, green, white), so this checks which wall was hit.
    rows = np.asarray(p.scene.triangles.material)[prim]
    np.testing.assert_array_equal(a["albedo"].reshape(-1, 3), np.asarray(p.scene.materials.albedo)[rows])
    assert len({tuple(c) for c in a["albedo"].reshape(-1, 3)}) >= 3


def test_normals_are_unit_and_face_the_camera(cornell, reference):
    _, a = cornell
    _, d, _, _ = reference
    n = a["normal"].reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-6)  # float32 unit vectors
    assert ((n * d).sum(-1) < 0).all()


def test_a_miss_has_infinite_depth_and_zero_elsewhere():
    scene = jaxrt.make_scene(triangles=[[[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0]]],
                             materials=[jaxrt.make_material(albedo=(0.2, 0.4, 0.6))])
    camera = jaxrt.make_camera(9, 7)
    a = render_aovs(scene, camera, ("depth", "albedo", "normal", "position"))
    miss = ~np.isfinite(a["depth"])
    assert miss[0, 0] and not miss[3, 4] and miss.sum() > 20  # corners miss the small triangle, the centre hits
    assert np.isposinf(a["depth"][miss]).all()
    for k in ("albedo", "normal", "position"):
        assert (a[k][miss] == 0).all()
    np.testing.assert_allclose(a["albedo"][3, 4], [0.2, 0.4, 0.6], rtol=1e-7)  # float32 of the given colour
    np.testing.assert_allclose(a["depth"][3, 4], 3.0, rtol=T_RTOL)  # camera at z = -3, triangle at z = 0


def test_chunks_do_not_change_the_result(monkeypatch, cornell):
    import jaxrt.aov as aov

    p, a = cornell
    monkeypatch.setattr(aov, "CHUNK", 100)  # not a divisor of 256: the last chunk is padded
    jax.clear_caches()
    b = aov.render_aovs(p.scene, p.camera, AOVS)
    for k in AOVS:
        np.testing.assert_array_equal(b[k], a[k])


def test_unknown_name():
    p = jaxrt.get_preset("cornell", 4, 4)
    with pytest.raises(jaxrt.SceneError, match="aov: unknown output 'colour'"):
        render_aovs(p.scene, p.camera, ("depth", "colour"))
