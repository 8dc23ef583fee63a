"""BVH traversal variants side by side: time, loop trips, lane use, and answers against brute force.

    python benchmarks/bvh_traversal.py                         # 1.3e6 triangles, 128 x 128 rays
    python benchmarks/bvh_traversal.py --subdivisions 5 --size 64 --rounds 2

The scene of ``benchmarks/bvh.py`` (the course box with an icosphere of
``20 * 4**k`` triangles), the ``cornell`` camera's pixel-centre rays (closest
hit) and, from the light, one shadow segment to each hit point (occlusion,
shared origin), Möller-Trumbore. Per variant: compile time, median time of
both queries over rounds (variants in turns), the traversal's loop trips,
how many of the lane-trips had a ray and how many of those were at a leaf
(the lanes' useful share), and the answers: the camera hits and shadow
verdicts that differ from the first variant over all rays, and from brute
force over ``--check`` rays of each kind.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jaxrt  # noqa: E402  (sets XLA flags first)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from _harness import compile_time, header, median_ms, peak_rss_mb, time_in_turns  # noqa: E402
from bvh import scene_with_sphere  # noqa: E402
from jaxrt.accel import BruteForce  # noqa: E402
from jaxrt.accel import bvh as B  # noqa: E402
from jaxrt.camera import camera_rays  # noqa: E402
from jaxrt.vec import V3  # noqa: E402

#: name -> traversal with the signature of :func:`jaxrt.accel.bvh.traverse` (plus ``stats``).
VARIANTS = {
    "batches of 1024, lock step (before)": lambda *a, **k: B.traverse_batches(*a, **k),
    "pool 2048, 1 triangle/trip": lambda *a, **k: B.traverse_pool(*a, lanes=2048, per_trip=1, **k),
    "pool 2048, 4 triangles/trip": lambda *a, **k: B.traverse_pool(*a, lanes=2048, per_trip=4, **k),
    "pool 1024, 1 triangle/trip": lambda *a, **k: B.traverse_pool(*a, lanes=1024, per_trip=1, **k),
    "pool 4096, 1 triangle/trip": lambda *a, **k: B.traverse_pool(*a, lanes=4096, per_trip=1, **k),
    "pool 512, 1 triangle/trip": lambda *a, **k: B.traverse_pool(*a, lanes=512, per_trip=1, **k),
    "pool 1024, 2 triangles/trip": lambda *a, **k: B.traverse_pool(*a, lanes=1024, per_trip=2, **k),
}


def queries(scene, size: int):
    """Camera rays (pixel centres) and the shadow segments from the light to their hits."""
    p = jaxrt.get_preset("cornell", size, size)
    ys, xs = np.mgrid[0:size, 0:size] + 0.5
    o, d = camera_rays(p.camera, jnp.asarray(xs.reshape(-1), jnp.float32), jnp.asarray(ys.reshape(-1), jnp.float32))
    hit = BVH_REF.closest(scene, o, d)
    t = jnp.where(hit.prim >= 0, hit.t, 0.0)
    point = V3(o.x + t * d.x, o.y + t * d.y, o.z + t * d.z)
    light = V3(*scene.light.position)
    sd = V3(point.x - light.x, point.y - light.y, point.z - light.z)
    s_max = jnp.where(hit.prim >= 0, 1.0 - 1e-3, 0.0)  # short of the hit point: its own surface
    return (o, d), (light, sd, s_max)


BVH_REF = B.BVHIntersector()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subdivisions", type=int, default=8)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--check", type=int, default=256, help="rays of each kind checked against brute force")
    ap.add_argument("--only", nargs="*", help="substrings of the variants to run")
    args = ap.parse_args()
    header("BVH traversal variants")
    scene = scene_with_sphere(args.subdivisions)
    builds = []
    for _ in range(2):  # the first also starts JAX
        t0 = time.perf_counter()
        bvh = B.build(np.asarray(scene.triangles.vertices))
        builds.append(time.perf_counter() - t0)
    build_s = builds[-1]
    scene = scene.replace(bvh=bvh)
    print(f"{scene.triangles.count} triangles, build {build_s:.2f} s, depth {bvh.depth}, {bvh.nodes} nodes, "
          f"SAH cost {B.sah_cost(bvh):.1f}; {args.size} x {args.size} camera rays + as many shadow segments; "
          f"median of {args.rounds} rounds")
    (co, cd), (so, sd, s_max) = queries(scene, args.size)
    table, test = bvh.tri, B.corner_test("moller-trumbore")
    variants = {k: v for k, v in VARIANTS.items() if not args.only or any(s in k for s in args.only)}

    def frame(walk, stats=False):
        def f(bvh, table, co, cd, so, sd, s_max):
            c = walk(bvh, table, test, co, cd, jnp.inf, any_hit=False, stats=stats)
            s = walk(bvh, table, test, so, sd, s_max, any_hit=True, stats=stats)
            return (c, s)
        return jax.jit(f)

    inputs = (bvh, table, co, cd, so, sd, s_max)
    calls, compiles, answers, trips = {}, {}, {}, {}
    for name, walk in variants.items():
        compiles[name], compiled = compile_time(frame(walk), *inputs)
        calls[name] = lambda c=compiled: jax.block_until_ready(c(*inputs))
        (ct, cp), (_, sp) = calls[name]()
        answers[name] = np.asarray(cp), np.asarray(sp) >= 0
        (_, _, cs), (_, _, ss) = frame(walk, stats=True)(*inputs)
        trips[name] = [np.asarray(x) for x in (cs, ss)]
    cpu = {}
    samples = time_in_turns(calls, repeats=1, rounds=args.rounds, cpu=cpu)
    # Brute force on a few rays of each kind.
    rng = np.random.default_rng(0)
    pick = jnp.asarray(rng.choice(cd.x.shape[0], args.check, replace=False))
    brute = BruteForce()
    b_cam = np.asarray(brute.closest(scene, co, V3(*(c[pick] for c in cd))).prim)
    b_sh = np.asarray(brute.occluded(scene, so, V3(*(c[pick] for c in sd)), s_max[pick]))
    first = next(iter(variants))
    n_rays = cd.x.shape[0]
    print()
    print("| variant | compile s | wall ms (both queries) | CPU ms | trips camera / shadow | lanes on a ray | of them at a leaf "
          "| differ from first (camera / shadow) | differ from brute force |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in variants:
        cam, sh = answers[name]
        (ct, con, clf), (st, son, slf) = trips[name]
        lanes = con + son
        total = {k: int(v) for k, v in (("trips", ct + st),)}
        width = min(1024 if "batches" in name else int(name.split()[1].rstrip(",")), n_rays)
        use = lanes / (float(total["trips"]) * width)
        print(f"| {name} | {compiles[name]:.1f} | {median_ms(samples[name]):.0f} | {median_ms(cpu[name]):.0f} | {int(ct)} / {int(st)} | "
              f"{use:.0%} | {(clf + slf) / lanes:.0%} | {int((cam != answers[first][0]).sum())} / "
              f"{int((sh != answers[first][1]).sum())} | {int((cam[np.asarray(pick)] != b_cam).sum())} / "
              f"{int((sh[np.asarray(pick)] != b_sh).sum())} of {args.check} |", flush=True)
    print(f"\n{n_rays} rays of each kind; peak RSS {peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
