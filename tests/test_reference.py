"""jaxrt's renders against the independent float64 reference in ``reference.py``.

The reference builds the box from the vertex table itself and takes only the
numbers of a preset's camera, light, ambient and spheres, so a match checks
jaxrt's scene construction, camera, both triangle tests, the sphere test,
shadows and the report's shading at once.
"""

from __future__ import annotations

import numpy as np
import pytest

import jaxrt
import reference as ref

# Its tests share module-scoped fixtures: pytest-xdist (--dist loadgroup) keeps them on one worker.
pytestmark = pytest.mark.xdist_group("reference")

SIZE = 64

#: Figures of the report rendered here: flat colour (2), a turned and moved
#: camera (4), direct light on the all-white box with the light moved (8),
#: hard shadows (13), shadows and ambient (14), and the spheres (15).
FIGURES = ("fig02", "fig04", "fig08", "fig13", "fig14", "fig15")
#: Figures 7-9 show the light on an all-white box (report §4.1).
WHITE_BOX = {"fig08"}
METHODS = ("moller-trumbore", "inverse")

#: A pixel is "off" when a channel differs by more than this: far above
#: float32 rounding of colours near 1 (~1e-7), far below the gap between any
#: two surfaces' colours or between lit and shadowed (> 0.05).
OFF = 1e-2
#: Pixels whose reference colour changes when the ray moves 1/64 pixel are
#: "ambiguous": silhouettes, creases between colours and shadow boundaries,
#: where a float32 renderer may rightly land on either side (its shadow-ray
#: origins are offset ~1e-4 scene units off the surface, which moves a
#: shadow boundary by up to ~1/100 pixel here). Only those may be off.
AMBIGUOUS_DELTA = 1 / 64
#: Pixels whose colour changes within 1e-4 pixel are exact ties: the pixel
#: centre lies on an edge (at 64x64 the room's corner diagonals hold about 60
#: of them), both answers are exactly right and which one a float32 renderer
#: gives is a coin flip (float32 rays are accurate to ~1e-5 pixel at this
#: focal length). They are left out of the count below.
TIE_DELTA = 1e-4
#: At most this fraction of the other pixels may be off.
MAX_OFF_FRACTION = 0.005
#: Mean absolute error over the unambiguous pixels: float32 against float64
#: gives ~5e-8 here; 1e-4 still fails on any systematic error in eq. 4-5 of
#: a few tenths of a percent (a wrong r^2, a missing pi, a shifted light).
MAX_MAE = 1e-4
#: The ambiguous set is a thin line; if it grew past this the comparison
#: would stop meaning anything, so it is checked too (64x64 has ~70).
MAX_AMBIGUOUS_FRACTION = 0.03


def _f64(x) -> np.ndarray:
    return np.asarray(x, np.float64)


def reference_scene(preset: jaxrt.Preset) -> ref.Scene:
    """The reference's own box with the preset's light, ambient, void and spheres."""
    s = preset.scene
    albedo = _f64(s.materials.albedo)
    spheres = [
        (c, r, albedo[m]) for c, r, m in zip(_f64(s.spheres.center), _f64(s.spheres.radius), np.asarray(s.spheres.material))
    ]
    white = {name: (1.0, 1.0, 1.0) for name in ref.SURFACE_NAMES} if preset.name in WHITE_BOX else None
    return ref.cornell_box_scene(
        surface_colours=white,
        spheres=spheres,
        light_position=_f64(s.light.position),
        light_power=_f64(s.light.power),
        ambient=_f64(s.ambient),
        void=_f64(s.void),
    )


def reference_camera(preset: jaxrt.Preset) -> ref.Camera:
    c = preset.camera
    return ref.make_camera(
        c.width, c.height, position=_f64(c.position), rotation=_f64(c.rotation), focal=float(c.focal)
    )


@pytest.fixture(scope="module", params=FIGURES)
def figure(request):
    """``(preset, reference image, ambiguous mask, tie mask)``, computed once per figure."""
    p = jaxrt.get_preset(request.param, SIZE, SIZE)
    scene, camera, shading, shadows = reference_scene(p), reference_camera(p), p.settings.shading, p.settings.shadows
    image = ref.render(scene, camera, shading, shadows)
    ambiguous = ref.ambiguous_pixels(scene, camera, shading, shadows, delta=AMBIGUOUS_DELTA, tol=OFF)
    ties = ref.ambiguous_pixels(scene, camera, shading, shadows, delta=TIE_DELTA, tol=OFF)
    return p, image, ambiguous, ties


@pytest.mark.parametrize("method", METHODS)
def test_render_matches_reference(figure, method):
    p, want, ambiguous, ties = figure
    got = np.asarray(jaxrt.render(p.scene, p.camera, p.settings.replace(method=method)), np.float64)
    assert got.shape == want.shape == (SIZE, SIZE, 3)
    assert ambiguous.mean() <= MAX_AMBIGUOUS_FRACTION, ambiguous.sum()
    err = np.abs(got - want)
    off = err.max(axis=-1) > OFF
    clear_off = off & ~ambiguous
    where = [tuple(map(int, yx)) for yx in np.argwhere(clear_off)[:5]]
    assert not clear_off.any(), f"{clear_off.sum()} pixels off away from any edge, e.g. (row, col) {where}"
    assert (off & ~ties).mean() <= MAX_OFF_FRACTION, f"{(off & ~ties).sum()} pixels off by > {OFF} (ties aside)"
    mae = err[~ambiguous].mean()
    assert mae <= MAX_MAE, mae


def test_box_geometry_matches_preset():
    """jaxrt's 30 triangles are the vertex table's, rounded once to float32."""
    want, _ = ref.cornell_box_triangles()
    got = _f64(jaxrt.get_preset("cornell", 8, 8).scene.triangles.vertices)
    assert got.shape == want.shape == (30, 3, 3)
    # Half a float32 ulp is the rounding error of one cast from float64.
    half_ulp = np.spacing(np.abs(want).astype(np.float32)).astype(np.float64) / 2
    assert np.all(np.abs(got - want) <= half_ulp)


def test_box_colours_and_normals_match_preset():
    """Each triangle has its surface's colour, and its normal is cross(v2 - v0, v1 - v0)."""
    scene = jaxrt.get_preset("fig14", 8, 8).scene
    box = ref.cornell_box_scene()
    got = _f64(scene.materials.albedo)[np.asarray(scene.triangles.material)]
    want = box.albedo[box.triangle_material]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-7)  # 0.15 and 0.75 rounded to float32
    # Normals from float32 vertices and a float32 cross product and norm: a
    # few ulps of 1.
    np.testing.assert_allclose(_f64(scene.triangles.normal), ref.triangle_normals(box.triangles), rtol=0, atol=1e-6)


def test_reference_shades_a_back_wall_point_by_hand():
    """Eq. 4-5 for one lit point of the back wall, worked out on paper, so the
    reference does not just agree with jaxrt but with the report."""
    box = ref.cornell_box_scene()
    o = np.array([0.0, 0.0, -3.0])
    target = np.array([0.5, -0.5, 1.0])  # above both blocks, in the light's view
    d = (target - o) / np.linalg.norm(target - o)
    to_light = np.array([0.0, -0.5, -0.7]) - target
    r2 = to_light @ to_light  # 0.25 + 2.89
    cos = 1.7 / np.sqrt(r2)  # normal (0, 0, -1) faces the camera
    want = 0.75 * (14 * cos / (4 * np.pi * r2) + 0.5)
    got = ref.radiance(box, o, d[None])[0]
    np.testing.assert_allclose(got, [want] * 3, rtol=1e-12)
    np.testing.assert_allclose(want, 0.6303, atol=1e-4)  # the same number, by calculator
