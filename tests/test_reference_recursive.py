"""jaxrt's bounce loop (report §7, §8, §10) against the plain recursive float64 reference.

``reference.trace`` follows one ray at a time by Python recursion, with its own
reflection, Snell refraction and Fresnel formulas in float64; jaxrt runs the
same recursion as a bounded loop over depth with a fixed number of ray slots
per pixel. The reference builds its own box and takes from the jaxrt preset
only numbers: materials (kind, colour, index, reflectance, absorption), light,
ambient, void, spheres, camera, ``max_bounces`` and ``min_weight``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest

import jaxrt
import reference as ref

# Its tests share module-scoped fixtures: pytest-xdist (--dist loadgroup) keeps them on one worker.
pytestmark = pytest.mark.xdist_group("reference_recursive")

SIZE = 32

#: ``(figure, model)``: mirrors (16), refraction only (17), smoked glass
#: (17_smoked), glass with reflection and a semi-specular block (29).
CASES = (
    ("fig16", "report"), ("fig17", "report"), ("fig17_smoked", "report"),
    ("fig29", "report"), ("fig29", "physical"),
)

#: Tree-mode slots. Tree mode is exact while every pixel has at most this many
#: live rays at every depth; the reference's ray trees at 32x32 have at most
#: 14 (fig. 29, report model; 5 with Fresnel, 1 without glass_fresnel, where
#: jaxrt uses one slot anyway), which ``test_slots_hold_every_ray_tree``
#: checks. Twice that leaves room for rays whose float32 weight lands just
#: above ``min_weight`` where the float64 one is just below.
SLOTS = 32

#: A pixel is "off" when a channel differs by more than this: far above
#: float32 rounding, below the gap between lit and shadowed or between two
#: surfaces' colours (> 0.05).
OFF = 1e-2
#: Pixels whose reference colour changes by more than ``OFF`` when the camera
#: ray moves 1/64 pixel are "ambiguous" (``reference.edge_pixels``, the idea
#: of ``ambiguous_pixels`` in test_reference.py, with the recursive render):
#: silhouettes, colour creases and shadow boundaries, seen directly or in a
#: mirror or through glass, where a float32 renderer may rightly land on
#: either side. Only the other pixels are compared.
AMBIGUOUS_DELTA = 1 / 64
#: The ambiguous set is a thin line (4-6 % of a 32x32 frame, where an edge
#: pixel is a larger share than at 64x64); past this the comparison would stop
#: meaning anything.
MAX_AMBIGUOUS_FRACTION = 0.08
#: Mean absolute error over the unambiguous pixels. Measured (fast kernel,
#: the preset default): 2e-6 to 3e-6 for figs. 16-17, 4e-5 (report) and 6e-6
#: (physical) for fig. 29. Nearly all of it is jaxrt's float32 spawn offset
#: (``jaxrt.shading.spawn``: 2**-13 of the larger of the distance travelled
#: and the primitive's size, 3e-4 units for a camera ray, against the
#: reference's 1e-9): with that offset put into the reference the MAE falls
#: to 2e-8 to 4e-8 with the plain kernel, 1e-6 with the fast one. 1e-4 still
#: fails on a wrong weight on any branch a few percent of the pixels take (a
#: 5 % smoked loss applied on exit too, T and 1 - T swapped, a missing TIR).
MAX_MAE = 1e-4
#: Unambiguous pixels allowed off by more than ``OFF``: a ray that circles
#: inside the glass sphere by total internal reflection carries that offset
#: (1/1000 of the sphere's radius, which tilts its chord) through up to 20
#: bounces; the worst such pixel of fig. 29 is 8e-3 off, just under OFF. At
#: most 2 of 1024 pixels may pass OFF.
MAX_CLEAR_OFF = 2


def _f64(x) -> np.ndarray:
    return np.asarray(x, np.float64)


def reference_material(scene: jaxrt.Scene, row: int) -> ref.Material:
    m = scene.materials
    return ref.Material(
        tuple(map(float, _f64(m.albedo)[row])), m.kinds[row], float(_f64(m.ior)[row]),
        float(_f64(m.reflectance)[row]), float(_f64(m.absorption)[row]),
    )


def reference_scene(preset: jaxrt.Preset) -> ref.Scene:
    """The reference's own box, with the preset's materials per surface, spheres and lighting."""
    s = preset.scene
    assert s.area_light is None  # the reference has the lab's point light only
    _, names = ref.cornell_box_triangles()  # the same order as jaxrt's (test_reference.py)
    rows: dict[str, set] = {}
    for name, row in zip(names, np.asarray(s.triangles.material)):
        rows.setdefault(name, set()).add(int(row))
    assert all(len(r) == 1 for r in rows.values()), rows  # one material per surface
    spheres = [
        (c, r, reference_material(s, int(m)))
        for c, r, m in zip(_f64(s.spheres.center), _f64(s.spheres.radius), np.asarray(s.spheres.material))
    ]
    return ref.cornell_box_scene(
        surface_materials={name: reference_material(s, min(r)) for name, r in rows.items()},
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


def reference_options(settings: jaxrt.Settings) -> ref.Options:
    return ref.Options(
        shading=settings.shading, shadows=settings.shadows, model=settings.model,
        max_bounces=settings.max_bounces, min_weight=settings.min_weight,
    )


def ambiguous(scene: ref.Scene, camera: ref.Camera, options: ref.Options) -> np.ndarray:
    render_at = lambda offset: ref.render_recursive(scene, camera, options, offset)  # noqa: E731
    return ref.edge_pixels(render_at, delta=AMBIGUOUS_DELTA, tol=OFF)


@functools.lru_cache(maxsize=None)
def _case(name: str, model: str) -> SimpleNamespace:
    """Everything the tests compare for one figure, computed once."""
    p = jaxrt.get_preset(name, SIZE, SIZE)
    settings = p.settings.replace(model=model)
    scene, camera, options = reference_scene(p), reference_camera(p), reference_options(settings)
    visits = []
    image = ref.render_recursive(scene, camera, options, visit=lambda *v: visits.append(v))
    tree = jaxrt.render(p.scene, p.camera, settings.replace(branching="tree", slots=SLOTS))
    return SimpleNamespace(
        preset=p, settings=settings, scene=scene, camera=camera, options=options, image=image,
        visits=np.asarray(visits, np.float64), ambiguous=ambiguous(scene, camera, options),
        tree=_f64(tree),
    )


@pytest.fixture(scope="module", params=CASES, ids=["-".join(c) for c in CASES])
def case(request):
    return _case(*request.param)


def assert_matches(got, want, ambiguous, max_mae, max_clear_off):
    assert got.shape == want.shape == (SIZE, SIZE, 3)
    assert ambiguous.mean() <= MAX_AMBIGUOUS_FRACTION, ambiguous.sum()
    err = np.abs(got - want)
    clear_off = (err.max(-1) > OFF) & ~ambiguous
    where = [tuple(map(int, yx)) for yx in np.argwhere(clear_off)[:5]]
    assert clear_off.sum() <= max_clear_off, f"{clear_off.sum()} pixels off away from any edge, e.g. {where}"
    mae = err[~ambiguous].mean()
    assert mae <= max_mae, mae
    return mae


def test_reference_weights_stay_in_0_1(case):
    """Every ray the recursion follows carries a share of its pixel in [0, 1],
    at least ``min_weight`` below the camera ray and no more than its parent's,
    and none is deeper than one past ``max_bounces`` (where the void is returned)."""
    pixel, depth, weight = case.visits.T
    camera_rays = depth == 0
    assert camera_rays.sum() == SIZE * SIZE and np.all(weight[camera_rays] == 1.0)
    secondary = weight[~camera_rays]
    assert len(secondary) > 50  # mirrors and glass are in view
    assert np.all((secondary >= case.options.min_weight) & (secondary <= 1.0)), (secondary.min(), secondary.max())
    assert depth.max() <= case.options.max_bounces + 1
    if case.preset.name == "fig29":  # glass splits: shares down to near min_weight
        assert secondary.min() < 1e-3
    # Visits come depth first, so a ray's parent is the last ray seen one level up.
    last = {}
    for d, w in zip(depth.astype(int), weight):
        if d > 0:
            assert w <= last[d - 1], (d, w, last[d - 1])
        last[d] = w


def test_slots_hold_every_ray_tree(case):
    """The reason SLOTS is enough: no pixel has more live rays at one depth."""
    per_depth = Counter(zip(case.visits[:, 0].astype(int), case.visits[:, 1].astype(int)))
    widest = max(per_depth.values())
    assert widest <= SLOTS // 2, widest
    if case.preset.name == "fig29":
        assert widest > 1  # the tree does branch


def test_tree_matches_reference(case):
    assert_matches(case.tree, case.image, case.ambiguous, MAX_MAE, MAX_CLEAR_OFF)


def test_bounce_limit_and_min_weight_match_reference():
    """Fig. 29 with 3 bounces and a 5 % weight cut, where both decide many
    pixels: rays still going after the third bounce return the (pale blue)
    void, and glass and semi-specular branches lighter than 5 % are not traced."""
    p = jaxrt.get_preset("fig29", SIZE, SIZE)
    settings = p.settings.replace(max_bounces=3, min_weight=0.05)
    scene, camera = reference_scene(p), reference_camera(p)
    options = reference_options(settings)
    want = ref.render_recursive(scene, camera, options)
    uncut = ref.render_recursive(scene, camera, dataclasses.replace(options, min_weight=p.settings.min_weight))
    changed = lambda a, b: np.mean(np.abs(a - b).max(-1) > OFF)  # noqa: E731
    # Measured: the cut changes 8 % of the pixels by more than OFF, the limit
    # (3 bounces against the preset's 20) 6.6 %.
    assert changed(want, uncut) > 0.03
    assert changed(uncut, _case("fig29", "report").image) > 0.03
    got = _f64(jaxrt.render(p.scene, p.camera, settings.replace(slots=SLOTS)))
    assert_matches(got, want, ambiguous(scene, camera, options), MAX_MAE, MAX_CLEAR_OFF)


#: Stochastic branching (one child drawn by weight, reweighted): samples per
#: pixel, and seeds averaged to steady the RMSE.
SPP = (16, 256)
SEEDS = (0, 1, 2)


def test_stochastic_mean_converges_to_reference_like_one_over_sqrt_spp():
    """Unbiased: the RMSE to the reference falls like ``spp ** -1/2``, so 16x the
    samples divide it by 4.

    Compared over the unambiguous pixels: at an edge a float32 ray may land on
    the other side, a fixed difference that no number of samples removes. The
    stochastic mode's ``min_weight`` cut applies to a path's total weight
    (glass sends it on whole), the tree's to each branch: the limits differ by
    ~1e-4 per pixel, far below the RMSE at 256 samples (~3.5e-3).
    """
    c = _case("fig29", "report")
    clean = ~c.ambiguous

    def rmse_to_reference(settings, seed):
        image = _f64(jaxrt.render(c.preset.scene, c.preset.camera, settings, seed))
        return np.sqrt(np.mean((image - c.image)[clean] ** 2))

    rmse = {}
    for spp in SPP:
        stochastic = c.settings.replace(branching="stochastic", spp=spp)
        rmse[spp] = np.mean([rmse_to_reference(stochastic, seed) for seed in SEEDS])
    # 16 = 2**4 times the samples: ratio 16**a for error ~ spp**-a. The band
    # [3.0, 5.3] is a in [0.40, 0.60] (measured 3.8 over 3 seeds; one seed's
    # ratio lies in 3.5-4.1): a biased mode would flatten to ~1, a broken
    # reweighting shows as a plateau too.
    ratio = rmse[16] / rmse[256]
    assert 3.0 <= ratio <= 5.3, rmse
    # And small: measured 3.5e-3 at 256 samples (1.3e-2 at 16, over 4).
    assert rmse[256] < 1e-2, rmse


def _first_hits(name: str, kinds: tuple[str, ...]):
    """Reference scene, camera rays and first hits of a figure, kept where the material is one of ``kinds``."""
    p = jaxrt.get_preset(name, SIZE, SIZE)
    scene = reference_scene(p)
    o, d = ref.pixel_rays(reference_camera(p))
    hits = ref.closest_hits(scene, o, d)
    keep = hits.hit & np.isin([scene.materials[m].kind for m in np.maximum(hits.material, 0)], kinds)
    assert keep.sum() > 10  # in view
    return scene, d, hits, np.flatnonzero(keep)


@pytest.mark.parametrize("model", ["report", "physical"])
def test_glass_children_share_the_parent_weight(model):
    """At every glass_fresnel hit in view, the reflected and refracted rays carry
    ``1 - T`` and ``T`` of the parent's weight (eq. 12): energy is kept."""
    scene, d, hits, glass = _first_hits("fig29", ("glass_fresnel",))
    options = ref.Options(model=model, max_bounces=0, min_weight=0.0)  # children end at once, in the void
    for k in glass:
        children = []
        parent = 0.37  # any share of the pixel
        colour = ref.shade(scene, ref._one(hits, k), d[k], 0, parent, options, lambda *v: children.append(v))
        weights = np.asarray([w for _, w in children])
        assert len(children) in (1, 2) and all(depth == 1 for depth, _ in children)
        assert np.all((weights > 0) & (weights <= parent))
        np.testing.assert_allclose(weights.sum(), parent, rtol=1e-12)
        # Both children returned the void: the colour is their shares of it.
        np.testing.assert_allclose(colour, weights.sum() / parent * scene.void, rtol=1e-12)


def test_smoked_glass_keeps_95_percent_on_entering():
    scene, d, hits, glass = _first_hits("fig17_smoked", ("glass",))
    options = ref.Options(max_bounces=0)
    for k in glass:
        children = []
        ref.shade(scene, ref._one(hits, k), d[k], 0, 1.0, options, lambda *v: children.append(v))
        # Camera rays enter from the air, and enter at under 90 degrees: no TIR.
        assert [w for _, w in children] == [pytest.approx(0.95, abs=1e-8)]  # 0.05 rounded to float32


def test_mirror_at_the_bounce_limit_shows_the_void():
    """max_bounces=0: a camera ray that hits a mirror has a child at depth 1,
    past the limit, which returns the void colour exactly (§7)."""
    scene, d, hits, mirror = _first_hits("fig16", ("mirror",))
    scene = dataclasses.replace(scene, void=np.array([0.0, 1.0, 0.0]))
    for k in mirror:
        colour = ref.shade(scene, ref._one(hits, k), d[k], 0, 1.0, ref.Options(max_bounces=0))
        np.testing.assert_array_equal(colour, [0.0, 1.0, 0.0])


def test_reference_optics_by_hand():
    """The reference's own refraction and Fresnel against numbers worked out on paper."""
    n = np.array([0.0, 0.0, 1.0])  # outward normal of a glass surface
    theta = np.radians(40.0)
    d = np.array([np.sin(theta), 0.0, -np.cos(theta)])  # from the air, 40 degrees off the normal
    i = ref.interface(d, n, 1.52)
    assert i.entering and i.n1 == 1.0 and i.n2 == 1.52
    cos_t = ref.cos_transmitted(i)
    t = ref.refracted_direction(d, i, cos_t)
    np.testing.assert_allclose(np.linalg.norm(t), 1.0, rtol=1e-14)
    np.testing.assert_allclose(np.hypot(t[0], t[1]), np.sin(theta) / 1.52, rtol=1e-14)  # Snell
    assert t[2] < 0 and t[0] > 0  # on into the glass, on the same side of the normal
    # Report model: eq. 8, 1 - (1/1.52)^2 sin^2 40 = 0.8212...
    np.testing.assert_allclose(ref.transmitted_fraction(i, cos_t, "report"), 1 - np.sin(theta) ** 2 / 1.52**2)
    np.testing.assert_allclose(ref.transmitted_fraction(i, cos_t, "report"), 0.82116, atol=1e-5)
    # Normal incidence: R = ((1.52 - 1) / 2.52)^2 = 0.04258, T_report = 1.
    i0 = ref.interface(-n, n, 1.52)
    np.testing.assert_allclose(ref.fresnel_reflectance(i0, ref.cos_transmitted(i0)), 0.04258, atol=1e-5)
    assert ref.transmitted_fraction(i0, ref.cos_transmitted(i0), "report") == 1.0
    # Brewster's angle, atan(1.52): p light is not reflected, so R = rs / 2.
    b = np.arctan(1.52)
    ib = ref.interface(np.array([np.sin(b), 0.0, -np.cos(b)]), n, 1.52)
    cb = ref.cos_transmitted(ib)
    rs = ((np.cos(b) - 1.52 * cb) / (np.cos(b) + 1.52 * cb)) ** 2
    np.testing.assert_allclose(ref.fresnel_reflectance(ib, cb), rs / 2, rtol=1e-12)
    # From inside past the critical angle asin(1/1.52) = 41.1 degrees: TIR.
    inside = ref.interface(np.array([np.sin(np.radians(42)), 0.0, np.cos(np.radians(42))]), n, 1.52)
    assert not inside.entering and inside.n1 == 1.52
    assert ref.cos_transmitted(inside) is None
    assert ref.fresnel_reflectance(inside, None) == 1.0 and ref.transmitted_fraction(inside, None, "report") == 0.0
    # Just inside the critical angle it refracts, grazing the surface.
    below = ref.interface(np.array([np.sin(np.radians(41)), 0.0, np.cos(np.radians(41))]), n, 1.52)
    assert ref.cos_transmitted(below) < 0.1
