"""The BVH intersector (jaxrt.accel.bvh): a valid tree, the brute force's answers, no leaks."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import jaxrt
from jaxrt.accel import BVHIntersector, BruteForce, make_intersector
from jaxrt.accel.bvh import LEAF, build, corner_test, refit, sah_cost, traverse, traverse_batches
from jaxrt.meshes import Mesh
from jaxrt.scene import make_material, make_scene
from jaxrt.scenes._presets import cornell_scene
from jaxrt.vec import V3

# Its tests share module-scoped fixtures: pytest-xdist (--dist loadgroup) keeps them on one worker.
pytestmark = pytest.mark.xdist_group("bvh")


def _leaves(bvh):
    """Every leaf ``(first, count)`` reachable from the root (host-side walk)."""
    child = np.asarray(bvh.child)
    out, todo = [], [int(bvh.root)]
    while todo:
        ref = todo.pop()
        if ref < 0:
            enc = ~ref
            out.append((enc >> 3, enc & 7))
        else:
            todo += child[ref].tolist()
    return out


@pytest.mark.parametrize("case,cluster", [("sphere", 32), ("soup", 32), ("one", 32), ("stacked", 32), ("soup", 1)])
def test_tree_is_a_partition_with_exact_boxes(case, cluster):
    rng = np.random.default_rng(1)
    if case == "sphere":
        m = trimesh.creation.icosphere(subdivisions=3)
        tris = m.vertices[m.faces]
    elif case == "soup":
        tris = rng.normal(size=(777, 1, 3)) + rng.normal(scale=0.05, size=(777, 3, 3))
    elif case == "one":
        tris = rng.normal(size=(1, 3, 3))
    else:  # identical centroids: no bin separates them, the median split must
        tris = np.repeat(rng.normal(size=(1, 3, 3)), 50, axis=0)
    bvh = build(tris, cluster=cluster)
    leaves = _leaves(bvh)
    covered = np.concatenate([np.arange(f, f + c) for f, c in leaves])
    # Every BVH slot in exactly one leaf, every triangle in exactly one slot.
    np.testing.assert_array_equal(np.sort(covered), np.arange(len(tris)))
    np.testing.assert_array_equal(np.sort(np.asarray(bvh.order)), np.arange(len(tris)))
    assert all(1 <= c <= LEAF for _, c in leaves)
    # Boxes recomputed bottom-up from the triangles equal the built ones bit for bit; so do the corners.
    again = refit(bvh, jnp.asarray(tris, jnp.float32))
    np.testing.assert_array_equal(np.asarray(again.box), np.asarray(bvh.box))
    np.testing.assert_array_equal(np.asarray(again.tri), np.asarray(tris, np.float32)[np.asarray(bvh.order)].reshape(-1, 9))


def test_clustered_build_costs_about_what_a_full_sah_build_does():
    """The SAH top over Morton clusters gives up little against binned SAH over every triangle
    (``cluster=1``) on a mesh and on a thin soup, and on the mesh beats the linear BVH (Morton
    splits only: everything one cluster)."""
    rng = np.random.default_rng(2)
    m = trimesh.creation.icosphere(subdivisions=4)
    sphere = m.vertices[m.faces]
    soup = rng.normal(size=(3000, 1, 3)) * [4.0, 1.0, 0.3] + rng.normal(scale=0.05, size=(3000, 3, 3))
    cost = {(name, c): sah_cost(build(tris, cluster=c))
            for name, tris in (("sphere", sphere), ("soup", soup)) for c in (1, 32, len(tris))}
    # Measured: sphere 35.6 (full SAH) / 36.7 (clusters) / 37.2 (linear), soup 14.5 / 15.8 / 15.9.
    # The margins: a tenth of the full build's cost, as docs/performance.md reports for 1e5-1e6 meshes.
    assert cost["sphere", 32] <= 1.05 * cost["sphere", 1], cost
    assert cost["soup", 32] <= 1.1 * cost["soup", 1], cost
    assert cost["sphere", 32] < cost["sphere", len(sphere)], cost


def _rays(rng, n, centre, spread):
    o = rng.normal(size=(n, 3)) * spread + centre
    target = rng.normal(size=(n, 3)) * 0.4
    d = target - o
    return V3(*jnp.asarray(o.T, jnp.float32)), V3(*jnp.asarray(d.T, jnp.float32))


@pytest.fixture(scope="module")
def mixed_scene():
    """An icosphere, a random soup and two spheres: 1 600 triangles."""
    rng = np.random.default_rng(7)
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    soup = rng.normal(size=(320, 1, 3)) * 0.8 + rng.normal(scale=0.08, size=(320, 3, 3))
    return make_scene(triangles=soup, meshes=[(Mesh(m.vertices, m.faces), 1)],
                      spheres_center=[[0.6, 0.0, 0.0], [-0.4, 0.5, 0.2]], spheres_radius=[0.2, 0.15],
                      spheres_material=[1, 0], materials=[make_material(), make_material()], bvh=True)


def test_closest_and_occluded_match_brute_force(mixed_scene):
    rng = np.random.default_rng(3)
    o, d = _rays(rng, 6000, np.array([0.0, 0.0, -3.0]), 1.0)
    bvh, brute = BVHIntersector(), BruteForce()
    h1 = jax.jit(bvh.closest)(mixed_scene, o, d)
    h2 = jax.jit(brute.closest)(mixed_scene, o, d)
    p1, p2 = np.asarray(h1.prim), np.asarray(h2.prim)
    assert (p1 >= 0).sum() > 3000  # the test means something: most rays hit
    np.testing.assert_array_equal(p1, p2)
    hit = p1 >= 0
    # Brute force truncates t to its packed key (2**-19 relative here); the BVH's t is exact.
    np.testing.assert_allclose(np.asarray(h1.t)[hit], np.asarray(h2.t)[hit], rtol=2**-17)
    t_max = jnp.asarray(rng.uniform(0.5, 4.0, 6000), jnp.float32)
    b1 = np.asarray(jax.jit(bvh.occluded)(mixed_scene, o, d, t_max))
    b2 = np.asarray(jax.jit(brute.occluded)(mixed_scene, o, d, t_max))
    assert 1000 < b1.sum() < 5000
    np.testing.assert_array_equal(b1, b2)


def test_ray_pool_matches_the_lock_step_walk(mixed_scene):
    """traverse (a lane pool refilled from the ray queue, one triangle a trip) gives the lock-step
    batches' answers exactly: the same nodes and triangles are tested, in another order of trips."""
    rng = np.random.default_rng(6)
    o, d = _rays(rng, 3000, np.array([0.0, 0.0, -3.0]), 1.0)
    bvh = mixed_scene.bvh
    test = corner_test("moller-trumbore")

    @jax.jit
    def both(o, d):
        return traverse(bvh, bvh.tri, test, o, d, jnp.inf, False), traverse_batches(bvh, bvh.tri, test, o, d, jnp.inf, False)

    (t1, p1), (t2, p2) = both(o, d)
    assert (np.asarray(p1) >= 0).sum() > 1000
    np.testing.assert_array_equal(np.asarray(p1), np.asarray(p2))
    np.testing.assert_array_equal(np.asarray(t1), np.asarray(t2))


def test_shared_origin_rays_match(mixed_scene):
    """Camera and shadow rays pass one origin as three scalars."""
    rng = np.random.default_rng(4)
    _, d = _rays(rng, 3000, np.array([0.0, 0.0, -3.0]), 0.0)
    o = V3(*jnp.asarray([0.0, 0.0, -3.0], jnp.float32))
    h1 = BVHIntersector().closest(mixed_scene, o, d)
    h2 = BruteForce().closest(mixed_scene, o, d)
    np.testing.assert_array_equal(np.asarray(h1.prim), np.asarray(h2.prim))


def test_no_leaks_through_shared_edges_and_vertices_of_a_closed_mesh(method="watertight"):
    """1e6 rays aimed exactly at a closed mesh's own edges and vertices (their float32
    corners, midpoints, anywhere along them) never get through it.

    From the centre, every ray must hit. From outside, rays come in within
    about 20 degrees of the surface normal, far from grazing any facet (a
    ray that grazes a silhouette edge may rightly miss), so each must hit.
    """
    m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    scene = make_scene(meshes=[(Mesh(m.vertices, m.faces), 0)], materials=[make_material()], bvh=True)
    v = np.asarray(scene.triangles.points, np.float64)
    edges = m.edges_unique
    rng = np.random.default_rng(0)
    n = 1_000_000
    k = rng.integers(0, len(edges), n)
    s = rng.choice([0.0, 1.0, 0.5, rng.uniform()], n)  # vertices, midpoints, anywhere on the edge
    target = v[edges[k, 0]] * (1 - s[:, None]) + v[edges[k, 1]] * s[:, None]
    origin = target * rng.uniform(1.5, 4.0, (n, 1)) + rng.normal(scale=0.05, size=(n, 3))
    intersector = BVHIntersector(method)

    @jax.jit
    def misses(o, t):
        outside = intersector.closest(scene, V3(*o.T), V3(*(t - o).T))
        inside = intersector.closest(scene, V3(*jnp.zeros(3)), V3(*t.T))
        return jnp.sum(outside.prim < 0), jnp.sum(inside.prim < 0)

    total = np.zeros(2, int)
    for chunk in np.array_split(np.arange(n), 8):
        total += np.asarray(misses(jnp.asarray(origin[chunk], jnp.float32), jnp.asarray(target[chunk], jnp.float32)))
    assert total.tolist() == [0, 0]


def test_watertight_matches_the_one_ray_oracle_and_moller_trumbore(mixed_scene):
    from jaxrt.accel import Reference

    rng = np.random.default_rng(5)
    o, d = _rays(rng, 3000, np.array([0.0, 0.0, -3.0]), 1.0)
    h = BVHIntersector("watertight").closest(mixed_scene, o, d)
    ref = Reference("watertight").closest(mixed_scene, o, d)
    mt = BruteForce("moller-trumbore").closest(mixed_scene, o, d)
    p = np.asarray(h.prim)
    assert (p >= 0).sum() > 1500
    np.testing.assert_array_equal(p, np.asarray(ref.prim))
    # Away from edges every test finds the same triangle.
    assert (p == np.asarray(mt.prim)).mean() > 0.999


def _with_bvh(scene):
    return scene.replace(bvh=build(np.asarray(scene.triangles.vertices)))


@pytest.fixture(scope="module")
def box_with_mesh():
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.35)
    mesh = Mesh(m.vertices + np.array([0.1, 0.3, -0.2]), m.faces)
    return _with_bvh(cornell_scene(meshes=[(mesh, make_material("diffuse", (0.8, 0.6, 0.2)))]))


def test_auto_kernel_uses_the_scene_bvh(box_with_mesh, monkeypatch):
    import jaxrt.scene

    assert isinstance(make_intersector("auto", scene=box_with_mesh), BVHIntersector)
    small = jaxrt.get_preset("cornell", 8, 8).scene
    assert small.bvh is None and isinstance(make_intersector("auto", scene=small), BruteForce)
    # make_scene builds one from BVH_MIN_TRIANGLES on (lowered here to keep the test small).
    monkeypatch.setattr(jaxrt.scene, "BVH_MIN_TRIANGLES", 80)
    m = trimesh.creation.icosphere(subdivisions=1)
    one = lambda k: make_scene(meshes=[(Mesh(m.vertices, m.faces[:k]), 0)], materials=[make_material()])  # noqa: E731
    assert one(80).bvh is not None and one(79).bvh is None


def test_render_matches_brute_force(box_with_mesh):
    p = jaxrt.get_preset("cornell", 40, 40)
    fast = np.asarray(jaxrt.render(box_with_mesh, p.camera, dataclasses.replace(p.settings, kernel="fast")))
    tree = np.asarray(jaxrt.render(box_with_mesh, p.camera, dataclasses.replace(p.settings, kernel="bvh")))
    assert fast.std() > 0.05
    # Same hits; brute force's t is short by up to 2**-19 relative, which moves
    # the shaded point and its light distance by as much: 1e-4 of a pixel value.
    np.testing.assert_allclose(tree, fast, atol=1e-4)


def test_moved_area_light_refits_the_tree():
    from jaxrt.lights import move_area_light

    m = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    mesh = Mesh(m.vertices + np.array([0.0, 0.4, 0.0]), m.faces)
    scene = _with_bvh(cornell_scene(area_light=(2, 2, False), closed=True, meshes=[(mesh, make_material())]))
    moved = move_area_light(scene, jnp.asarray([0.05, 0.1, 0.02]))
    np.testing.assert_array_equal(np.asarray(moved.bvh.box),
                                  np.asarray(refit(scene.bvh, moved.triangles.vertices).box))
    assert not np.array_equal(np.asarray(moved.bvh.box), np.asarray(scene.bvh.box))
    p = jaxrt.get_preset("cornell", 24, 24)
    fast = np.asarray(jaxrt.render(moved, p.camera, dataclasses.replace(p.settings, kernel="fast")))
    tree = np.asarray(jaxrt.render(moved, p.camera, dataclasses.replace(p.settings, kernel="bvh")))
    np.testing.assert_allclose(tree, fast, atol=1e-4)
