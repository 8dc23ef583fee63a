"""jaxrt against Mitsuba 3 on one exported mesh scene file, direct light, in one run.

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so python benchmarks/peers_mesh.py
    python benchmarks/peers_mesh.py --subdivisions 4 --size 128 --rounds 3

The scene: the course Cornell box with a smooth icosphere (``20 * 4**k``
triangles, vertex normals ``v / r``) on its floor, Lambertian
(``model="physical"``, no ambient), the lab's point light. It is written once
with ``jaxrt export`` machinery (:func:`jaxrt.export_scene`), and both
renderers read that same file: jaxrt through :func:`jaxrt.load_scene`,
Mitsuba through ``mi.load_file``. Both trace direct light with one shadow ray
per sample and smooth shading from the PLY's vertex normals.

Rows: jaxrt at pixel centres (1 spp) and with ``aa="jittered:16:all"`` (16
jittered rays per pixel and the centre), Mitsuba at 1 and 16 spp (``direct``,
box filter). Error: relative mean absolute error (sum |a - ref| / sum ref)
against a Mitsuba render at ``--reference-spp`` of the same file (what a
box-filtered render converges to). Timing: compile apart, then the renderers
in turns, median over ``--rounds`` rounds of ``--repeats`` frames.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))
os.environ.setdefault("JAXRT_CACHE_DIR", "off")

import jaxrt  # noqa: E402  (sets XLA flags before JAX starts)
import jax  # noqa: E402
import trimesh  # noqa: E402
from _harness import compile_time, header, median_ms  # noqa: E402
from jaxrt.meshes import Mesh  # noqa: E402
from jaxrt.scene import add_meshes, make_material  # noqa: E402


def mesh_preset(k: int, size: int):
    """The box with a smooth icosphere of ``20 * 4**k`` triangles on its floor."""
    ball = trimesh.creation.icosphere(subdivisions=k, radius=0.35)
    v = np.asarray(ball.vertices, np.float64)
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    mesh = Mesh(v + np.array([-0.3, 0.65, 0.1]), np.asarray(ball.faces), normals=n)
    p = jaxrt.get_preset("cornell", size, size)
    scene = add_meshes(p.scene.replace(ambient=jax.numpy.zeros(3)),
                       [(mesh, make_material("diffuse", (0.8, 0.8, 0.8)))])
    return jaxrt.Preset("mesh", f"box + icosphere of {len(ball.faces)} triangles", scene, p.camera,
                        p.settings.replace(model="physical"))


def rel_error(image, reference) -> float:
    return float(np.abs(np.asarray(image, np.float64) - reference).sum() / np.abs(reference).sum())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--subdivisions", type=int, default=5, help="icosphere level k: 20 * 4**k triangles")
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--reference-spp", type=int, default=1024)
    args = parser.parse_args()
    header("jaxrt against Mitsuba 3 llvm_ad_rgb on one exported mesh scene, direct light")

    import drjit as dr
    import mitsuba as mi

    mi.set_variant("llvm_ad_rgb")
    print(f"mitsuba {mi.__version__}, drjit {dr.__version__}, variant {mi.variant()}")
    preset = mesh_preset(args.subdivisions, args.size)
    print(f"scene: {preset.description}, {preset.scene.triangles.count} triangles in all, "
          f"{args.size} x {args.size}\n", flush=True)

    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "mesh.xml")
        t0 = time.perf_counter()
        jaxrt.export_scene(preset, path)
        export_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        loaded = jaxrt.load_scene(path)
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        mscene = mi.load_file(path)
        mload_s = time.perf_counter() - t0
        print(f"export {export_s:.2f} s; load: jaxrt {load_s:.2f} s (BVH build included: "
              f"{loaded.scene.bvh is not None}), Mitsuba {mload_s:.2f} s\n", flush=True)
        print(f"reference: Mitsuba at {args.reference_spp} spp ...", flush=True)
        reference = np.asarray(mi.render(mscene, spp=args.reference_spp, seed=12345), np.float64)[..., :3]

        def m_render(spp, seed):
            img = mi.render(mscene, spp=spp, seed=seed)
            dr.eval(img)
            dr.sync_thread()
            return img

        calls, rows = {}, []
        for spp in (1, 16):
            settings = loaded.settings.replace(aa="none" if spp == 1 else "jittered:16:all")
            frame = jax.jit(lambda s, c, settings=settings: jaxrt.render_image(s, c, settings))
            c_s, compiled = compile_time(frame, loaded.scene, loaded.camera)
            image = np.asarray(compiled(loaded.scene, loaded.camera))
            calls[f"jaxrt {spp}"] = lambda compiled=compiled: compiled(loaded.scene, loaded.camera).block_until_ready()
            rows.append((f"jaxrt {spp}", c_s, image))
            t0 = time.perf_counter()
            m_image = np.asarray(m_render(spp, 0))[..., :3]
            rows.append((f"mitsuba {spp}", time.perf_counter() - t0, m_image))
            calls[f"mitsuba {spp}"] = lambda spp=spp: m_render(spp, 1)
        times = {name: [] for name in calls}
        for _ in range(args.rounds):
            for name, call in calls.items():
                call()  # one untimed frame after the other renderer's batch
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    call()
                    times[name].append(time.perf_counter() - t0)

    print("| renderer | spp | compile/first s | ms/frame | rel. MAE vs reference |")
    print("|---|---|---|---|---|")
    for name, c_s, image in rows:
        who, spp = name.split()
        print(f"| {who} | {spp} | {c_s:.2f} | {median_ms(times[name]):.1f} | {rel_error(image, reference):.2e} |")
    print()
    for spp in (1, 16):
        ratio = median_ms(times[f"mitsuba {spp}"]) / median_ms(times[f"jaxrt {spp}"])
        print(f"ratio at {spp} spp (Mitsuba ms / jaxrt ms): {ratio:.2f}")


if __name__ == "__main__":
    main()
