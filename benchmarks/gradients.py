"""Gradients (issue 17): forward+backward against forward, per integrator; memory against depth.

    flock /tmp/jaxrt-bench.lock python benchmarks/gradients.py              # 256 x 256
    python benchmarks/gradients.py --size 64 --depths 1 2 4 8 --mitsuba-spp 64

Four tables, in one run:

1. Per integrator (``direct`` on ``fig15``, ``whitted`` on ``fig17`` with
   ``max_bounces`` = ``--bounces``), at ``--size``: the forward frame as
   rendered (``gradients="off"``), the forward frame with
   ``gradients="interior"`` and ``jax.value_and_grad`` of the frame's sum with
   respect to every material parameter, the light and the camera. Compile
   time apart; median of ``--repeats`` x ``--rounds`` runs in turns; XLA's
   own buffer plan (``compiled.memory_analysis()``: arguments, outputs and
   temporaries, the peak of what the program allocates).
2. ``whitted``'s forward+backward temporaries against ``max_bounces``, with
   the per-depth ``jax.checkpoint`` of the dense loop and without it
   (``jaxrt.integrators.whitted.CHECKPOINT_DEPTHS``): what reverse mode keeps
   per depth.
3. If Mitsuba 3 imports: the gradient of the frame's sum with respect to the
   back wall's albedo on the same Cornell box (``model="physical"``, no
   ambient, point light, direct light only), jaxrt's box-filtered
   :func:`jaxrt.diff.render_image` (edge term off: albedo moves no edge)
   against Mitsuba's ``prb`` and ``prb_reparam`` or, from Mitsuba 3.6 on, ``prb_projective`` (``max_depth=2``), with
   times, Mitsuba's noise from ``--mitsuba-seeds`` seeds.
4. The same gradient through the path integrator (``--path-depth``, default 4:
   light bounced up to three times) at ``--path-size``, jaxrt's reverse mode of
   its own estimator against Mitsuba's ``prb`` at the same ``max_depth``,
   Russian roulette off in both.

    python benchmarks/gradients.py --skip integrators depth mitsuba --path-size 64 --mitsuba-spp 16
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
os.environ.setdefault("JAXRT_CACHE_DIR", "off")

import jaxrt  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from _harness import compile_time, header, median_ms, time_in_turns  # noqa: E402

from jaxrt import diff  # noqa: E402
from jaxrt.integrators import whitted  # noqa: E402


def params_of(scene, camera):
    return dict(albedo=scene.materials.albedo, ior=scene.materials.ior, light_position=scene.light.position,
                light_power=scene.light.power, camera_position=camera.position, focal=camera.focal)


def apply(scene, camera, p):
    scene = scene.replace(materials=scene.materials.replace(albedo=p["albedo"], ior=p["ior"]),
                          light=jaxrt.PointLight(p["light_position"], p["light_power"]))
    return scene, jaxrt.Camera(p["camera_position"], camera.rotation, p["focal"], camera.width, camera.height)


def grad_program(scene, camera, settings):
    def loss(p):
        s, c = apply(scene, camera, p)
        return jnp.sum(jaxrt.render_image(s, c, settings))

    return jax.jit(jax.value_and_grad(loss))


def mib(compiled) -> str:
    m = compiled.memory_analysis()
    total = m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes
    return f"{total / 2**20:8.1f} MiB (temporaries {m.temp_size_in_bytes / 2**20:.1f})"


def per_integrator(size: int, bounces: int, repeats: int, rounds: int) -> None:
    print(f"## forward against forward+backward, {size}x{size}\n")
    print("| integrator | program | compile s | median ms | ratio to forward | XLA buffers |")
    print("|---|---|---:|---:|---:|---|")
    for name, preset in (("direct", "fig15"), ("whitted", "fig17")):
        p = jaxrt.get_preset(preset, size, size)
        settings = p.settings.replace(integrator=name, max_bounces=bounces)
        scene, camera = p.scene, p.camera
        params = params_of(scene, camera)
        frame = jax.jit(lambda s, c, st=settings: jaxrt.render_image(s, c, st))
        interior = jax.jit(lambda s, c, st=settings.replace(gradients="interior"): jaxrt.render_image(s, c, st))
        grad = grad_program(scene, camera, settings.replace(gradients="interior"))
        rows = {}
        for label, fn, args in (("forward", frame, (scene, camera)), ("forward, interior", interior, (scene, camera)),
                                ("forward+backward", grad, (params,))):
            seconds, compiled = compile_time(fn, *args)
            rows[label] = (seconds, compiled, args)
        calls = {k: (lambda c=v[1], a=v[2]: jax.block_until_ready(c(*a))) for k, v in rows.items()}
        times = time_in_turns(calls, repeats=repeats, rounds=rounds)
        base = median_ms(times["forward"])
        for label, (seconds, compiled, _) in rows.items():
            ms = median_ms(times[label])
            print(f"| {name} ({preset}) | {label} | {seconds:.1f} | {ms:.1f} | {ms / base:.2f} | {mib(compiled)} |")
    print()


def memory_against_depth(size: int, depths) -> None:
    print(f"## whitted (fig17) forward+backward buffers against max_bounces, {size}x{size}\n")
    print("| max_bounces | checkpoint per depth | no checkpoint |")
    print("|---:|---|---|")
    p = jaxrt.get_preset("fig17", size, size)
    params = params_of(p.scene, p.camera)
    for depth in depths:
        cells = []
        for flag in (True, False):
            whitted.CHECKPOINT_DEPTHS = flag
            settings = p.settings.replace(max_bounces=depth, gradients="interior")
            _, compiled = compile_time(grad_program(p.scene, p.camera, settings), params)
            cells.append(mib(compiled))
        whitted.CHECKPOINT_DEPTHS = True
        print(f"| {depth} | {cells[0]} | {cells[1]} |")
    print()


def jaxrt_albedo_gradients(loss, albedo, row: int, seeds: int):
    """``jax.grad`` of ``loss(albedo, seed)``: compile seconds, row ``row`` of the gradient per seed
    ``(seeds, 3)``, the mean loss over the seeds, and the median ms of one gradient."""
    seconds, compiled = compile_time(jax.jit(jax.grad(loss)), albedo, jnp.uint32(0))
    g = np.stack([np.asarray(compiled(albedo, jnp.uint32(s)))[row] for s in range(seeds)])
    forward = jax.jit(loss)
    value = float(np.mean([float(forward(albedo, jnp.uint32(s))) for s in range(seeds)]))
    t = time_in_turns({"jaxrt": lambda: jax.block_until_ready(compiled(albedo, jnp.uint32(0)))}, repeats=3, rounds=1)
    return seconds, g, value, median_ms(t["jaxrt"])


def mitsuba_albedo_gradients(mi, dr, ms, integrator, row: int, spp: int, seeds: int):
    """Mitsuba's d(sum of the frame)/d(albedo of mesh ``row``) per seed: gradients ``(seeds, 3)``,
    the frames' sums and the seconds per gradient (forward and backward)."""
    params = mi.traverse(ms)
    key = next(k for k in params.keys() if k.startswith(f"mesh{row}.") and k.endswith("reflectance.value"))
    values, sums, times = [], [], []
    for s in range(seeds):
        dr.enable_grad(params[key])
        params.update()
        start = time.perf_counter()
        img = mi.render(ms, params, spp=spp, seed=s, integrator=integrator)
        dr.backward(dr.sum(img))
        values.append(np.asarray(dr.grad(params[key])).reshape(-1)[:3])
        sums.append(float(np.asarray(img, np.float64).sum()))
        times.append(time.perf_counter() - start)
        dr.set_grad(params[key], 0)
    return np.stack(values), sums, times


def against_mitsuba(size: int, spp: int, seeds: int) -> None:
    try:
        import drjit as dr
        import mitsuba as mi
    except Exception as e:  # noqa: BLE001  (a missing or broken install: say so and go on)
        print(f"## Mitsuba 3: not importable ({type(e).__name__}: {e}); table 3 skipped\n")
        return
    from peers import mitsuba_scene

    mi.set_variant("llvm_ad_rgb")
    print(f"## d(sum of the frame)/d(back wall albedo), {size}x{size}, mitsuba {mi.__version__} llvm_ad_rgb\n")
    preset = jaxrt.get_preset("cornell", size, size)
    scene = preset.scene.replace(ambient=jnp.zeros(3))
    settings = preset.settings.replace(model="physical", integrator="direct", kernel="fast")
    row = next(i for i, (name, _) in enumerate(jaxrt.scenes.cornell.SURFACES) if name == "back wall")
    edges = diff.edge_table(scene)

    def loss(albedo, seed):
        s = scene.replace(materials=scene.materials.replace(albedo=albedo))
        return jnp.sum(diff.render_image(s, preset.camera, settings, seed, edges=edges, pixel_samples=spp,
                                         edge_samples=0))

    seconds, g, _, ms_per = jaxrt_albedo_gradients(loss, scene.materials.albedo, row, seeds)
    print("| renderer | spp | d/d albedo (r, g, b) | std over seeds | median ms |")
    print("|---|---:|---|---|---:|")
    print(f"| jaxrt diff.render_image (compile {seconds:.1f} s) | {spp} | {np.round(g.mean(0), 4).tolist()} | "
          f"{np.round(g.std(0), 4).tolist()} | {ms_per:.1f} |")
    with tempfile.TemporaryDirectory() as folder:
        for integrator in ("prb", "prb_reparam", "prb_projective"):
            ms = mitsuba_scene(mi, scene, preset.camera, folder, spp)
            try:
                m = mi.load_dict({"type": integrator, "max_depth": 2})
            except RuntimeError:  # prb_reparam left Mitsuba in 3.6, for prb_projective
                print(f"| mitsuba {integrator} | not in this Mitsuba | | | |")
                continue
            v, _, times = mitsuba_albedo_gradients(mi, dr, ms, m, row, spp, seeds)
            print(f"| mitsuba {integrator} | {spp} | {np.round(v.mean(0), 4).tolist()} | {np.round(v.std(0), 4).tolist()} | "
                  f"{median_ms(times[1:] or times):.1f} |")
    print()


def against_mitsuba_path(size: int, spp: int, seeds: int, max_depth: int) -> None:
    """d(sum of the frame)/d(back wall albedo) through the path integrator against Mitsuba's ``prb``.

    The course box, ``model="physical"``, no ambient, the point light; both
    trace ``max_depth`` (jaxrt's ``max_depth`` is Mitsuba's: the exporter maps
    one to the other) with Russian roulette out of reach (``rr_depth`` 100),
    so both estimators are smooth in the albedo. jaxrt differentiates its
    estimator in reverse mode (``gradients="interior"``, ``early_exit=False``,
    ``compact=0``: a fixed trip count); Mitsuba replays the path (``prb``).
    """
    try:
        import drjit as dr
        import mitsuba as mi
    except Exception as e:  # noqa: BLE001  (a missing or broken install: say so and go on)
        print(f"## Mitsuba 3: not importable ({type(e).__name__}: {e}); table 4 skipped\n")
        return
    from peers import mitsuba_scene

    mi.set_variant("llvm_ad_rgb")
    print(f"## path, max_depth {max_depth}: d(sum of the frame)/d(back wall albedo), {size}x{size}, {spp} spp, "
          f"mitsuba {mi.__version__} llvm_ad_rgb prb\n")
    preset = jaxrt.get_preset("cornell", size, size)
    scene = preset.scene.replace(ambient=jnp.zeros(3))
    settings = preset.settings.replace(model="physical", integrator="path", gradients="interior", max_depth=max_depth,
                                       rr_depth=100, early_exit=False, compact=0, spp=spp)
    row = next(i for i, (name, _) in enumerate(jaxrt.scenes.cornell.SURFACES) if name == "back wall")

    def loss(albedo, seed):
        s = scene.replace(materials=scene.materials.replace(albedo=albedo))
        return jnp.sum(jaxrt.render_image(s, preset.camera, settings, seed))

    seconds, g, value, ms_per = jaxrt_albedo_gradients(loss, scene.materials.albedo, row, seeds)
    print("| renderer | spp | sum of the frame | d/d albedo (r, g, b) | std over seeds | median ms |")
    print("|---|---:|---:|---|---|---:|")
    print(f"| jaxrt path, reverse mode (compile {seconds:.1f} s) | {spp} | {value:.4f} | {np.round(g.mean(0), 4).tolist()} | "
          f"{np.round(g.std(0), 4).tolist()} | {ms_per:.1f} |")
    with tempfile.TemporaryDirectory() as folder:
        ms = mitsuba_scene(mi, scene, preset.camera, folder, spp)
        m = mi.load_dict({"type": "prb", "max_depth": max_depth, "rr_depth": 100})
        v, sums, times = mitsuba_albedo_gradients(mi, dr, ms, m, row, spp, seeds)
        print(f"| mitsuba prb | {spp} | {np.mean(sums):.4f} | {np.round(v.mean(0), 4).tolist()} | "
              f"{np.round(v.std(0), 4).tolist()} | {median_ms(times[1:] or times):.1f} |")
    print()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--bounces", type=int, default=6)
    parser.add_argument("--depths", type=int, nargs="*", default=[1, 2, 4, 8])
    parser.add_argument("--depth-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--mitsuba-spp", type=int, default=16)
    parser.add_argument("--mitsuba-seeds", type=int, default=4)
    parser.add_argument("--path-size", type=int, default=64)
    parser.add_argument("--path-depth", type=int, default=4)
    parser.add_argument("--skip", nargs="*", default=[], choices=["integrators", "depth", "mitsuba", "mitsuba-path"])
    args = parser.parse_args()
    header("gradients: forward+backward against forward, memory against depth, Mitsuba's prb")
    if "integrators" not in args.skip:
        per_integrator(args.size, args.bounces, args.repeats, args.rounds)
    if "depth" not in args.skip:
        memory_against_depth(args.depth_size, args.depths)
    if "mitsuba" not in args.skip:
        against_mitsuba(args.size, args.mitsuba_spp, args.mitsuba_seeds)
    if "mitsuba-path" not in args.skip:
        against_mitsuba_path(args.path_size, args.mitsuba_spp, args.mitsuba_seeds, args.path_depth)


if __name__ == "__main__":
    main()
