"""Tests for jaxrt.preview: GL probing, the meshes built from a scene, screenshots, the notebook template."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import preview as pvw
from jaxrt.io import encode_srgb
from jaxrt.scenes.cornell import COLOURS, SURFACES


def _green(img, margin=60):
    """Pixels whose green beats red and blue by ``margin``: in the Cornell box only the floor."""
    g = img.astype(int)
    return (g[..., 1] > g[..., 0] + margin) & (g[..., 1] > g[..., 2] + margin)


# --------------------------------------------------------------------------
# GL probing
# --------------------------------------------------------------------------


def test_gl_is_available_here():
    # The CI image installs libegl1 libgl1-mesa-dri (and libosmesa6); the probe must find one.
    assert pvw.gl_available() is True
    assert pvw.gl_backend() in pvw.GL_WINDOWS


def test_a_crashing_probe_means_no_gl(monkeypatch):
    # Without a GL library VTK segfaults: the probe's child dies, the parent must just say None.
    monkeypatch.setattr(pvw, "_PROBE", "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)")
    assert pvw._run_probe("vtkEGLRenderWindow") is None
    monkeypatch.setattr(pvw, "_PROBE", "import time; time.sleep(30)")
    assert pvw._run_probe("vtkEGLRenderWindow", timeout=1.0) is None


def test_preview_without_gl_names_the_debian_packages(monkeypatch):
    monkeypatch.setattr(pvw, "gl_backend", lambda: None)
    p = jaxrt.get_preset("cornell", 16, 16)
    with pytest.raises(RuntimeError, match="libegl1 libgl1-mesa-dri") as info:
        pvw.preview(p.scene, p.camera)
    assert "libosmesa6" in str(info.value)


# --------------------------------------------------------------------------
# Meshes
# --------------------------------------------------------------------------


def test_triangle_mesh_has_the_scenes_triangles_colours_and_normals():
    scene = jaxrt.cornell_scene()
    mesh = pvw.triangle_mesh(scene)
    assert mesh.n_cells == scene.triangles.count == 30
    # Cell i is triangle i, coloured by its material: two triangles per room surface, ten per block.
    counts = (2, 2, 2, 2, 2, 10, 10)
    expected = np.concatenate([np.tile(COLOURS[c], (n, 1)) for (_, c), n in zip(SURFACES, counts)])
    np.testing.assert_allclose(mesh.cell_data["albedo"], expected, rtol=1e-6)
    np.testing.assert_array_equal(mesh.cell_data["rgb"], encode_srgb(expected))
    assert tuple(mesh.cell_data["rgb"][0]) == tuple(encode_srgb(np.array([0.15, 0.75, 0.15])))  # the floor
    # VTK's right-hand normal of each cell is the scene's geometric normal (winding v0, v2, v1).
    faces = mesh.faces.reshape(-1, 4)[:, 1:]
    p = mesh.points[faces]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    np.testing.assert_allclose(n, np.asarray(scene.triangles.normal), atol=1e-5)


def test_sphere_mesh_lies_on_the_spheres():
    scene = jaxrt.cornell_scene(spheres=True)
    mesh = pvw.sphere_mesh(scene)
    centres = np.asarray(scene.spheres.center)
    radii = np.asarray(scene.spheres.radius)
    ids = mesh.cell_data["sphere"]
    assert set(ids.tolist()) == {0, 1}
    faces = mesh.faces.reshape(-1, 4)[:, 1:]
    for j in (0, 1):
        pts = mesh.points[np.unique(faces[ids == j])]
        np.testing.assert_allclose(np.linalg.norm(pts - centres[j], axis=1), radii[j], rtol=1e-5)
        albedo = np.asarray(scene.materials.albedo)[int(scene.spheres.material[j])]
        colours = mesh.cell_data["albedo"][ids == j]
        np.testing.assert_allclose(colours, np.tile(albedo, (len(colours), 1)))


def test_light_glyph_sits_on_the_light():
    scene = jaxrt.cornell_scene(light_position=(0.2, -0.3, 0.1))
    glyph = pvw.light_mesh(scene)
    np.testing.assert_allclose(glyph.center, (0.2, -0.3, 0.1), atol=1e-6)
    assert 0 < glyph.length < 0.2 * scene.scale


def test_camera_pyramid_follows_the_primary_rays():
    # A non-square, turned, moved camera with its own focal length: the pyramid's
    # edges must be the rays through the image corners, its base at `depth`.
    cam = jaxrt.move(jaxrt.rotate_yaw(jaxrt.make_camera(40, 30, focal=25.0), 0.7), right=0.3, down=-0.2)
    depth = 0.5
    corners = pvw.image_plane_corners(cam, depth)
    pos = np.asarray(cam.position)
    edges = np.array([[0, 0], [40, 0], [40, 30], [0, 30]], np.float32)  # TL, TR, BR, BL pixel edges
    _, d = jaxrt.primary_rays(cam, edges[:, 0], edges[:, 1])
    got = (corners - pos) / np.linalg.norm(corners - pos, axis=1, keepdims=True)
    np.testing.assert_allclose(got, np.asarray(d), atol=1e-6)
    np.testing.assert_allclose((corners - pos) @ np.asarray(cam.forward), depth, rtol=1e-6)
    m = pvw.camera_meshes(cam, depth)
    np.testing.assert_allclose(m["frustum"].points[0], pos)
    assert m["frustum"].n_lines == 5
    np.testing.assert_allclose(m["image_plane"].points, corners)
    # Row 0 of the image (top) is at texture t = 1, column 0 (left) at s = 0.
    np.testing.assert_allclose(m["image_plane"].active_texture_coordinates[0], (0.0, 1.0))
    # The up marker points against the camera's down axis.
    tip = m["up"].points[2] - (corners[0] + corners[1]) / 2
    assert tip @ np.asarray(cam.down) < 0


# --------------------------------------------------------------------------
# Screenshots
# --------------------------------------------------------------------------


def test_overview_preview_shape_and_floor():
    p = jaxrt.get_preset("cornell", 32, 32)
    img = pvw.preview(p.scene, p.camera, window_size=(320, 240))
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert img.std() > 20, "preview is blank"
    assert _green(img).mean() > 0.02, "the green floor is not in the preview"
    yellow = (img[..., 0] > 200) & (img[..., 1] > 180) & (img[..., 2] < 120)
    assert yellow.sum() >= 4, "the light glyph is not in the preview"
    # The green is the floor's: recolour the floor and it is gone.
    albedo = p.scene.materials.albedo.at[0].set(jnp.asarray([0.75, 0.15, 0.15]))
    red_floor = p.scene.replace(materials=p.scene.materials.replace(albedo=albedo))
    assert _green(pvw.preview(red_floor, p.camera, window_size=(320, 240))).mean() < 1e-3


def test_preview_with_image_rays_and_several_cameras():
    p = jaxrt.get_preset("fig14", 24, 24)
    image = jaxrt.render(p.scene, p.camera, p.settings)
    cams = [p.camera, jaxrt.move(p.camera, forward=-1.0)]
    start = np.tile(np.asarray(p.camera.position), (3, 1))
    end = np.array([[0.0, 1.0, 0.0], [0.5, 0.5, 1.0], [-0.5, 0.0, 1.0]])
    img = pvw.preview(p.scene, cams, image=image, rays=(start, end), window_size=(200, 150))
    assert img.shape == (150, 200, 3)
    red_ray = (img[..., 0] > 180) & (img[..., 1] < 60) & (img[..., 2] < 60)
    assert red_ray.sum() > 10, "the ray segments are not drawn"


@pytest.mark.parametrize("preset", ["fig02", "fig05"])
def test_camera_view_matches_the_flat_render(preset):
    # Rasterising the scene through the jaxrt camera (same centre, axes, FOV) must
    # give the flat render of fig. 2 except on edges, where rasteriser and ray
    # disagree by up to a pixel: a check of the whole camera model in one image.
    p = jaxrt.get_preset(preset, 64, 48)
    flat = encode_srgb(np.asarray(jaxrt.render(p.scene, p.camera, p.settings)))
    raster = pvw.preview(p.scene, p.camera, view="camera")
    assert raster.shape == flat.shape
    same = np.abs(raster.astype(int) - flat).max(-1) <= 2
    assert same.mean() > 0.97, f"only {same.mean():.3f} of pixels agree"


# --------------------------------------------------------------------------
# The notebook template
# --------------------------------------------------------------------------


def test_explorer_moves_like_the_presets_without_recompiling():
    p = jaxrt.get_preset("fig02", 24, 24)
    ex = pvw.Explorer(p.scene, p.camera, p.settings)
    # fig04 is "turn right, then move right along the turned axes": the same as the sliders.
    fig04 = jaxrt.get_preset("fig04", 24, 24)
    expected = np.asarray(jaxrt.render(fig04.scene, fig04.camera, fig04.settings))
    np.testing.assert_array_equal(ex.render(yaw=0.3, right=0.4), expected)
    scene, _, _ = ex.state(light_down=0.5)
    fig08 = jaxrt.get_preset("fig08", 24, 24)
    np.testing.assert_allclose(scene.light.position, fig08.scene.light.position, atol=1e-6)
    _, cam, _ = ex.state(focal_scale=2.0)
    assert float(cam.focal) == 48.0
    fig = ex.frame()
    size = jaxrt.compiled_count()
    fig = ex.frame(yaw=-0.4, forward=0.5, light_right=0.3, focal_scale=1.5)
    assert jaxrt.compiled_count() == size, "moving the camera or light recompiled the kernel"
    assert [a.get_title() for a in fig.axes] == ["jaxrt.render", "scene preview (pyvista)"]
    ex.close()


def test_explorer_light_sliders_move_an_area_light_its_surface_and_the_opening():
    # fig31: 16 uniform lights under an opening in the ceiling, closed by the light surface.
    p = jaxrt.get_preset("fig31", 24, 24)
    ex = pvw.Explorer(p.scene, p.camera, p.settings, show_preview=False)
    still = ex.render()
    R = np.asarray(p.camera.rotation)
    v0 = np.asarray(p.scene.triangles.vertices)
    emits = np.asarray(p.scene.materials.is_kind("emitter"))[np.asarray(p.scene.triangles.material)]
    ceiling = np.all(np.abs(v0[..., 1] + 1) < 1e-6, axis=1) & ~emits  # the ceiling round the hole

    def area(v):
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=-1).sum()

    # Along the ceiling: light, light surface and opening move together.
    scene, _, _ = ex.state(light_right=0.3, light_forward=0.2)
    step = R @ np.array([0.3, 0.0, 0.2])
    light = scene.area_light
    np.testing.assert_allclose(light.corner, np.asarray(p.scene.area_light.corner) + step, atol=1e-6)
    np.testing.assert_allclose(scene.light.position, light.centre, atol=1e-6)
    v1 = np.asarray(scene.triangles.vertices)
    np.testing.assert_allclose(v1[emits], v0[emits] + step, atol=1e-6)
    # The hole moved with it: the ceiling still covers the rest of the box's top, exactly.
    assert area(v1[ceiling]) == pytest.approx(area(v0[ceiling]), rel=1e-5)
    hole = v1[emits][..., [0, 2]].reshape(-1, 2)
    lo, hi = hole.min(0), hole.max(0)
    for tri in v1[ceiling]:  # no ceiling triangle overlaps the moved opening
        centre = tri.mean(0)[[0, 2]]
        assert not np.all((centre > lo + 1e-6) & (centre < hi - 1e-6))
    # "down" moves the light and its surface only.
    scene, _, _ = ex.state(light_down=0.3)
    v2 = np.asarray(scene.triangles.vertices)
    np.testing.assert_allclose(v2[emits], v0[emits] + R @ np.array([0.0, 0.3, 0.0]), atol=1e-6)
    np.testing.assert_array_equal(v2[~emits], v0[~emits])
    # The rendered image follows (the light went right: the right half brightens), without recompiling.
    size = jaxrt.compiled_count()
    moved = ex.render(light_right=0.3)
    assert jaxrt.compiled_count() == size, "moving the area light recompiled the kernel"
    assert np.abs(moved - still).max() > 0.05
    half = still.shape[1] // 2
    gain = moved.mean(axis=(0, 2)) - still.mean(axis=(0, 2))
    assert gain[half:].mean() > gain[:half].mean()
    # The opening stops at the walls: a huge step leaves every ceiling triangle inside the box.
    scene, _, _ = ex.state(light_right=50.0)
    assert np.abs(np.asarray(scene.triangles.vertices)[..., 0]).max() <= 1 + 1e-6


def test_explore_widget_has_the_sliders_and_raises_on_a_broken_first_frame():
    p = jaxrt.get_preset("fig02", 16, 16)
    ui = pvw.explore(p.scene, p.camera, p.settings, preview=False)
    sliders = [c for c in ui.children if hasattr(c, "min")]
    names = pvw.CAMERA_SLIDERS + pvw.LIGHT_SLIDERS
    assert [s.description for s in sliders] == [pvw.SLIDERS[k][3] for k in names]
    sliders[0].value = 0.25  # redraws through interactive without raising
    assert ui.kwargs["yaw"] == 0.25
    with pytest.raises(KeyError):
        pvw.Explorer(p.scene, p.camera, p.settings, show_preview=False).widget(("no_such_slider",))
    broken = pvw.Explorer(p.scene, p.camera, p.settings, show_preview=False)
    broken.frame = lambda **kw: 1 / 0  # noqa: E731
    with pytest.raises(ZeroDivisionError):
        broken.widget()


def test_explorer_extra_controls_reach_adjust():
    import ipywidgets

    p = jaxrt.get_preset("fig14", 16, 16)
    seen = []

    def dim(scene, camera, settings, power):
        seen.append(power)
        light = dataclasses.replace(scene.light, power=scene.light.power * power)
        return scene.replace(light=light), camera, settings

    ui = pvw.explore(p.scene, p.camera, p.settings, preview=False, adjust=dim, sliders=(),
                     extra={"power": ipywidgets.FloatSlider(value=1.0, min=0.0, max=2.0)})
    ex = ui.explorer
    assert seen == [1.0]  # the first frame went through adjust
    dark = ex.render(power=0.0)
    full = ex.render(power=1.0)
    ambient_only = np.asarray(p.scene.materials.albedo)[0] * np.asarray(p.scene.ambient)
    # No light: every floor pixel shows rho * N exactly (eq. 5 with D = 0).
    np.testing.assert_allclose(dark[-1, 8], ambient_only, rtol=1e-5)
    assert (full >= dark - 1e-6).all() and full.sum() > dark.sum()
    with pytest.raises(TypeError, match="unknown controls"):
        pvw.Explorer(p.scene, p.camera, p.settings).state(power=1.0)
