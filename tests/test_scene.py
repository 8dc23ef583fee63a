"""scene.py: validation at the edge names the field and the fix; pytree structure."""

import importlib.util
from pathlib import Path

import jax
import numpy as np
import pytest

import jaxrt
from jaxrt import SceneError, make_material, make_scene
from jaxrt.scenes.cornell import cornell_triangles

TRI = [[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]

_spec = importlib.util.spec_from_file_location("make_pinned", Path(__file__).parent / "data" / "make_pinned.py")
make_pinned = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_pinned)
#: Presets tests/test_pinned.py renders with their own settings (48 x 48), asserting
#: finite, non-black images as well as the pinned values.
PINNED_AS_THEY_ARE = {preset for preset, changes, _ in make_pinned.CASES.values() if not changes}
#: Presets the course notebooks render with their own settings at the size the notebook
#: tests use (JAXRT_NOTEBOOK_SIZE=32, tests/test_notebooks.py): rendered at that size here,
#: a preset's program is one compile for both (the persistent cache is shared), not two.
NOTEBOOK_SIZE = 32
IN_NOTEBOOKS = {"fig02", "fig03", "fig04", "fig05", "fig06", "fig07", "fig08", "fig09", "fig10", "fig11", "fig12",
                "fig13", "fig14", "fig15", "fig17", "fig22", "fig23", "fig24", "fig27", "fig28", "fig31", "fig32",
                "fig35", "fig36"}


def scene(**kw):
    args = dict(triangles=TRI, materials=[make_material()])
    args.update(kw)
    return make_scene(**args)


def test_cornell_box_has_thirty_triangles_in_the_unit_cube():
    tris, names = cornell_triangles()
    assert tris.shape == (30, 3, 3)
    assert np.abs(tris).max() == 1.0
    assert names.count("short block") == names.count("tall block") == 10
    s = jaxrt.cornell_scene()
    assert s.triangles.count == 30 and not s.has_spheres
    assert s.materials.kinds == ("diffuse",) * 7


def test_floor_is_at_plus_y_and_its_normal_points_up():
    s = jaxrt.cornell_scene()
    floor = np.asarray(s.triangles.vertices[:2])
    np.testing.assert_array_equal(floor[..., 1], 1.0)
    # normalize(cross(v2 - v0, v1 - v0)) points into the room, i.e. towards -y.
    np.testing.assert_allclose(np.asarray(s.triangles.normal[:2]), [[0, -1, 0]] * 2, atol=1e-7)


def test_scene_is_a_pytree_with_static_material_kinds():
    s = jaxrt.cornell_scene(spheres=True)
    leaves, tree = jax.tree_util.tree_flatten(s)
    assert all(isinstance(x, jax.Array) for x in leaves)
    rebuilt = jax.tree_util.tree_unflatten(tree, leaves)
    assert rebuilt.materials.kinds == s.materials.kinds
    # kinds are aux data: they are not leaves and they are part of the tree's identity
    other = s.replace(materials=s.materials.replace(kinds=("mirror",) + s.materials.kinds[1:]))
    assert jax.tree_util.tree_structure(other) != tree


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(triangles=[[[0, 0, 0], [1, 0, 0], [0, np.nan, 0]]]), r"triangles\[0, 2, 1\]"),
        (dict(triangles=[[[0, 0, 0], [1, 0, 0], [2, 0, 0]]]), r"triangles\[0\]: degenerate"),
        (dict(triangles=[[0, 0, 0]]), "triangles: expected shape"),
        (dict(spheres_center=[[0, 0, 0]], spheres_radius=[-1.0]), r"spheres_radius\[0\] is -1.0"),
        (dict(spheres_center=[[0, 0, 0]], spheres_radius=[0.0]), r"spheres_radius\[0\]"),
        (dict(spheres_center=[[0, 0, np.inf]], spheres_radius=[1.0]), r"spheres_center\[0, 2\]"),
        (dict(spheres_center=[[0, 0, 0]], spheres_radius=[1.0, 2.0]), "spheres_radius: expected 1"),
        (dict(materials=[make_material("velvet")]), r"materials\[0\].kind: unknown material 'velvet'"),
        (dict(materials=[make_material(albedo=(1, -1, 0))]), r"materials\[0\].albedo.*negative"),
        (dict(materials=[make_material(ior=0.5)]), r"materials\[0\].ior"),
        (dict(materials=[make_material(reflectance=1.5)]), r"materials\[0\].reflectance"),
        (dict(materials=[]), "materials: the scene needs"),
        (dict(triangle_material=[3]), "triangle_material: material id 3 is out of range"),
        (dict(triangle_material=[0.5]), "triangle_material: material ids must be integers"),
        (dict(light_position=(0, 0)), "light_position: expected three numbers"),
        (dict(light_position=(0, np.nan, 0)), "light_position.*not finite"),
        (dict(light_power=(-1, 0, 0)), "light_power.*negative"),
        (dict(triangles=None), "the scene is empty"),
    ],
)
def test_bad_scene_input_names_the_field(kwargs, field):
    with pytest.raises(SceneError, match=field):
        scene(**kwargs)


@pytest.mark.parametrize("w, h, field", [(0, 10, "width"), (10, -1, "height"), (10.5, 10, "width"), (10, 10**6, "height")])
def test_bad_image_size_names_the_field(w, h, field):
    with pytest.raises(SceneError, match=field):
        jaxrt.make_camera(w, h)


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(SceneError, match="unknown scene 'fig99'.*cornell"):
        jaxrt.get_preset("fig99")


@pytest.mark.parametrize("name", sorted(set(jaxrt.PRESETS) - PINNED_AS_THEY_ARE))
def test_every_preset_builds_and_renders_finite(name):
    # One test per preset, so pytest-xdist spreads their compiles over the workers and a
    # failure names the preset. Presets with the same scene shapes, kinds and settings
    # (fig07-fig12, the camera moves) share one compiled program. The presets
    # tests/test_pinned.py renders with their own settings are left to it: it checks
    # the same (finite, not black) on its 48 x 48 renders, and a second compile of
    # the same scene at 6 x 6 cost up to 70 s (fig39) in a cold CI run. Presets a
    # notebook renders are rendered at its size (IN_NOTEBOOKS).
    size = NOTEBOOK_SIZE if name in IN_NOTEBOOKS else 6
    p = jaxrt.get_preset(name, size, size)
    settings = p.settings
    if settings.integrator == "photon":
        # the compile is what this checks; the preset's 16 passes of 65536 photons would add
        # ~5-17 s of tracing each (tests/test_photon.py checks the photon mapper's numbers)
        settings = settings.replace(photons=2048, photon_passes=2)
    image = np.asarray(jaxrt.render(p.scene, p.camera, settings))
    assert np.isfinite(image).all() and image.max() > 0, name


@pytest.mark.parametrize(
    "kwargs, field",
    [
        # Finite in float64, infinite in the float32 the renderer uses: NaN pixels before.
        (dict(triangles=[[[0, 0, 0], [1e39, 0, 0], [0, 1, 0]]]), r"triangles\[0, 1, 0\] is 1e\+39, beyond float32"),
        (dict(spheres_center=[[0, 0, -1e39]], spheres_radius=[1.0]), r"spheres_center\[0, 2\] is -1e\+39"),
        (dict(spheres_center=[[0, 0, 0]], spheres_radius=[1e39]), r"spheres_radius\[0\] is 1e\+39"),
        (dict(spheres_center=[[0, 0, 0]], spheres_radius=[1e-50]), r"spheres_radius\[0\] is 1e-50.*not rounding to 0"),
        (dict(materials=[make_material(albedo=(1e39, 0, 0))]), r"materials\[0\].albedo is 1e\+39, beyond float32"),
        (dict(light_power=(1e39, 1, 1)), r"light_power is 1e\+39, beyond float32"),
        (dict(light_position=(0, 5e38, 0)), r"light_position is 5e\+38, beyond float32"),
        (dict(ambient=(0.5, 0.5, 4e38)), r"ambient is 4e\+38, beyond float32"),
        (dict(materials=[make_material(ior=1e39)]), r"materials\[0\].ior: 1e\+39 is not a finite float32 number"),
        # Text and booleans are not numbers (float() and np.asarray would take "1.5" and True).
        (dict(materials=[make_material(ior="abc")]), r"materials\[0\].ior: expected a number, got 'abc'"),
        (dict(materials=[make_material(ior="1.5")]), r"materials\[0\].ior: expected a number, got '1.5'"),
        (dict(materials=[make_material(ior=True)]), r"materials\[0\].ior: expected a number, got True"),
        (dict(materials=[make_material(reflectance="high")]), r"materials\[0\].reflectance: expected a number"),
        (dict(materials=[make_material(absorption=False)]), r"materials\[0\].absorption: expected a number"),
        (dict(materials=[make_material(reflectance=[0.5])]), r"materials\[0\].reflectance: expected a number"),
        (dict(materials=[make_material(albedo=("1", "0", "0"))]), r"materials\[0\].albedo: expected three numbers"),
        (dict(materials=[make_material(albedo=(True, False, True))]), r"materials\[0\].albedo: expected three"),
        (dict(light_position="0 0 0"), "light_position: expected three numbers, got '0 0 0'"),
        (dict(triangles=[[["0", "0", "0"], [1, 0, 0], [0, 1, 0]]]), "triangles: expected numbers"),
        (dict(spheres_center=[[0, 0, 0]], spheres_radius=["1"]), "spheres_radius: expected numbers"),
        (dict(spheres_center=[[0, 0, 0]], spheres_radius=[True]), "spheres_radius: expected numbers"),
        # Material rows: a misspelt key would silently fall back to its default.
        (dict(materials=[dict(kind="mirror", albdo=(1, 0, 0))]), r"materials\[0\]: unknown field 'albdo'"),
        (dict(materials=["mirror"]), r"materials\[0\]: expected a dict from make_material\(\)"),
        (dict(materials=[make_material(["mirror"])]), r"materials\[0\].kind: unknown material \['mirror'\]"),
        # Distinct in float64, one point in float32.
        (dict(triangles=[[[1, 1, 1], [1 + 1e-9, 1, 1], [1, 1 + 1e-9, 1]]]), r"triangles\[0\]: degenerate.*float32"),
    ],
)
def test_numbers_are_checked_as_the_float32_the_renderer_sees(kwargs, field):
    with pytest.raises(SceneError, match=field):
        scene(**kwargs)


@pytest.mark.parametrize(
    "scale, offset, message",
    [(1e8, 0.0, "extent 1e\\+08 world units"), (1e-7, 0.0, "extent 1e-07 world units"),
     (100.0, 3e7, "coordinates up to 3e\\+07 world units")],
)
def test_scenes_float32_cannot_resolve_get_a_warning(scale, offset, message):
    tri = np.asarray(TRI) * scale + offset
    with pytest.warns(UserWarning, match=f"scene: {message}.*rescale the scene"):
        scene(triangles=tri)
    with pytest.warns(UserWarning, match="extent 2e\\+08"):  # spheres count by their bounds
        scene(triangles=None, spheres_center=[[0.0, 0.0, 0.0]], spheres_radius=[1e8])


def test_ordinary_scenes_give_no_warning():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for tri_scale in (1e-4, 1.0, 1e4):  # the range the renderer is tested over
            scene(triangles=np.asarray(TRI) * tri_scale)
        jaxrt.cornell_scene(spheres=True)
        # numbers of every NumPy and Python kind still pass
        scene(triangles=np.asarray(TRI, np.float32), materials=[make_material(albedo=np.float16([1, 0, 0]),
                                                                              ior=np.float32(1.3))])
        scene(triangles=np.asarray(TRI, np.int64), materials=[make_material(albedo=[1, 0, 0], reflectance=1)])
