"""Cost growth with triangle count: brute force against the BVH, and the BVH's build.

    python benchmarks/bvh.py                       # 1e2 .. 1e6 triangles, 500 x 500
    python benchmarks/bvh.py --sizes 2 3 4 --size 200 --brute-max 6000

The course box (30 triangles) with an icosphere of ``20 * 4**k`` triangles
(``--sizes`` are the ``k``) in its middle, direct light with point-light
shadows (the ``cornell`` preset's settings), the default Möller-Trumbore
test. Per size: the BVH's host build (median of 3), its depth, nodes and SAH
cost, and the same for a full binned-SAH build (``build(..., cluster=1)``, the
tree the build made before it clustered); the frame's compile time and median
over rounds after a warm-up, for the BVH, for the full-SAH tree, and
(up to ``--brute-max`` triangles, past which it takes minutes a frame) for
brute force, timed in turns; the peak RSS; and the largest pixel difference
of the BVH frame against the brute-force frame (at the full size where brute
force ran, otherwise against a brute-force frame of the same scene at 64 x 64,
which the BVH also renders).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jaxrt  # noqa: E402  (sets XLA flags first)
import jax  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from _harness import compile_time, header, median_ms, peak_rss_mb, time_in_turns  # noqa: E402
from jaxrt.accel.bvh import build, sah_cost  # noqa: E402
from jaxrt.meshes import Mesh  # noqa: E402
from jaxrt.render import render_image  # noqa: E402
from jaxrt.scene import make_material  # noqa: E402
from jaxrt.scenes._presets import cornell_scene  # noqa: E402


def scene_with_sphere(k: int):
    m = trimesh.creation.icosphere(subdivisions=k, radius=0.35)
    mesh = Mesh(m.vertices + np.array([0.0, 0.3, -0.1]), m.faces)
    return cornell_scene(meshes=[(mesh, make_material("diffuse", (0.8, 0.6, 0.2)))], )


def frame(scene, size: int, kernel: str):
    p = jaxrt.get_preset("cornell", size, size)
    s = dataclasses.replace(p.settings, kernel=kernel)
    fn = jax.jit(lambda sc, cam: render_image(sc, cam, s))
    return fn, p.camera


#: Past this many triangles a 64 x 64 brute-force frame takes too much memory (at 81 920 it
#: asked XLA for 322 GB, at 20 510 it peaked at 19.9 GB of RSS), so the BVH frame is not
#: compared against one.
SMALL_BRUTE_MAX = 6000


def reset_peak_rss() -> None:
    """Start this process's resident-set high-water mark afresh (Linux: ``clear_refs`` 5), so
    that each row's peak is its own."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 3, 5, 6, 7, 8])
    ap.add_argument("--size", type=int, default=500)
    ap.add_argument("--brute-max", type=int, default=25000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    header("BVH against brute force: frame time by triangle count")
    print(f"{args.size} x {args.size}, direct light with shadows, Möller-Trumbore; "
          f"median of {args.rounds} rounds after one warm-up; times in ms")
    print()
    print("| triangles | build ms | depth | nodes | SAH cost | full-SAH build ms | full-SAH cost | BVH compile s "
          "| BVH frame ms | full-SAH tree frame ms | brute compile s | brute frame ms "
          "| brute / BVH | peak RSS MB | max abs diff |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for k in args.sizes:
        reset_peak_rss()
        scene = scene_with_sphere(k)
        n = scene.triangles.count
        verts = np.asarray(scene.triangles.vertices)
        builds, full_builds = [], []
        for _ in range(3):
            t0 = time.perf_counter()
            bvh = build(verts)
            builds.append(time.perf_counter() - t0)
        for _ in range(1 if n > 1e5 else 3):
            t0 = time.perf_counter()
            full = build(verts, cluster=1)
            full_builds.append(time.perf_counter() - t0)
        scenes = {"bvh": scene.replace(bvh=bvh), "full": scene.replace(bvh=full), "fast": scene.replace(bvh=bvh)}
        scene = scenes["bvh"]
        kernels = ["bvh", "full"] + (["fast"] if n <= args.brute_max else [])
        calls, compiles, images = {}, {}, {}
        for kernel in kernels:
            fn, cam = frame(scene, args.size, "bvh" if kernel == "full" else kernel)
            compiles[kernel], compiled = compile_time(fn, scenes[kernel], cam)
            calls[kernel] = lambda c=compiled, cam=cam, sc=scenes[kernel]: jax.block_until_ready(c(sc, cam))
            images[kernel] = np.asarray(calls[kernel]())
        samples = time_in_turns(calls, repeats=1, rounds=args.rounds)
        if "fast" in images:
            diff = float(np.abs(images["bvh"] - images["fast"]).max())
            diff_note = f"{diff:.1e}"
        elif n <= SMALL_BRUTE_MAX:
            small = {kern: np.asarray(frame(scene, 64, kern)[0](scene, frame(scene, 64, kern)[1]))
                     for kern in ("bvh", "fast")}
            diff_note = f"{float(np.abs(small['bvh'] - small['fast']).max()):.1e} (64²)"
        else:
            diff_note = "–"
        bvh_ms = median_ms(samples["bvh"])
        brute = (f"{compiles['fast']:.1f} | {median_ms(samples['fast']):.0f} | {median_ms(samples['fast']) / bvh_ms:.2f}"
                 if "fast" in samples else "– | – | –")
        full_diff = float(np.abs(images["bvh"] - images["full"]).max())
        print(f"| {n} | {1e3 * float(np.median(builds)):.0f} | {bvh.depth} | {bvh.nodes} | {sah_cost(bvh):.1f} "
              f"| {1e3 * float(np.median(full_builds)):.0f} | {sah_cost(full):.1f} | {compiles['bvh']:.1f} "
              f"| {bvh_ms:.0f} | {median_ms(samples['full']):.0f} | {brute} | {peak_rss_mb():.0f} | {diff_note} "
              f"(full-SAH tree: {full_diff:.1e}) |", flush=True)


if __name__ == "__main__":
    main()
