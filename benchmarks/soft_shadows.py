"""Soft shadows (report §11): time and error of uniform and jittered light grids,
and the final scene end to end.

    python benchmarks/soft_shadows.py                       # grids at 500 x 500
    python benchmarks/soft_shadows.py --size 250 --reference-side 32
    python benchmarks/soft_shadows.py --final               # fig39 at 2000 x 2000
    python benchmarks/soft_shadows.py --final --final-size 500
    python benchmarks/soft_shadows.py --final --devices 2       # the work queue on 2 host devices
    python benchmarks/soft_shadows.py --early-termination 250   # fig39 with min_weight 1e-4 and 0

* For L = 16, 64, 256 (uniform: figs 31-33, jittered: figs 35-37): compile
  time, median ms per frame after warm-up, shadow rays per second (L per
  camera hit; every pixel of the box is a hit), RMSE and maximum error
  against a jittered L = 4096 (64 x 64) reference, beside the report's times.
  Linear errors are dominated by the ceiling right beside the opening, where
  point lights 1e-3 below the surface give a near-singular 1/r^2; the RMSE of
  the displayed values (clipped to [0, 1]) is given beside them.
* ``--final``: ``jaxrt render --scene fig39`` in a fresh process, progress
  bar on (on stderr), with its wall time (compile included), its CPU time and
  peak resident memory (VmHWM); ``--devices N`` passes ``--devices N`` to the
  CLI (N host devices, one work-queue thread each).
* ``--early-termination SIZE``: fig39 at SIZE x SIZE through ``render_tiles``
  (what the CLI runs) with the preset's ``min_weight`` 1e-4 and with 0: the
  first call (compile included) and warm calls (median, CPU time), and the
  largest pixel difference between the two images.

The load average is printed before and after: the machine is shared, and
other work running at the same time shows up in wall times, less in CPU times.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("JAXRT_CACHE_DIR", "off")

import jaxrt  # noqa: E402  (sets XLA flags before JAX starts)
import jax  # noqa: E402
import numpy as np  # noqa: E402
from _harness import compile_time, header, median_ms, time_in_turns  # noqa: E402

from jaxrt import lights  # noqa: E402

#: The report's times (ms) for 500 x 500 without anti-aliasing.
REPORT_MS = {("uniform", 16): 8700, ("uniform", 64): 30600, ("uniform", 256): 118500,
             ("jittered", 16): 9400, ("jittered", 64): 33600, ("jittered", 256): 128600}


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def grid_scene(base, side: int, jittered: bool):
    return base.scene.replace(area_light=lights.with_grid(base.scene.area_light, side, side, jittered))


def grids(size: int, repeats: int, reference_side: int) -> None:
    base = jaxrt.get_preset("fig31", size, size)
    settings = base.settings
    frame = jax.jit(lambda scene, camera: jaxrt.render_image(scene, camera, settings))
    print(f"reference: jittered {reference_side}x{reference_side} = {reference_side**2} lights ...", flush=True)
    start = time.perf_counter()
    reference = np.asarray(frame(grid_scene(base, reference_side, True), base.camera))
    print(f"  ({time.perf_counter() - start:.1f} s)\n")
    rows, calls = [], {}
    for kind in ("uniform", "jittered"):
        for side in (4, 8, 16):
            scene = grid_scene(base, side, kind == "jittered")
            jax.clear_caches()  # a real compile, even when the reference had this grid
            c, compiled = compile_time(frame, scene, base.camera)
            image = np.asarray(compiled(scene, base.camera))
            rows.append((kind, side, c, image))
            calls[kind, side] = lambda compiled=compiled, scene=scene: compiled(scene, base.camera).block_until_ready()
    print(load(), flush=True)
    cpu0 = time.process_time()
    samples = time_in_turns(calls, repeats=repeats, rounds=2)
    # Every variant ran 1 + 2 * (1 + repeats) times; CPU time per frame over all of them.
    cpu_ms = (time.process_time() - cpu0) / (len(calls) * (1 + 2 * (1 + repeats))) * 1e3
    print(load())
    print(f"(mean CPU ms per frame over all variants: {cpu_ms:.0f}; both cores: up to 2x the wall time)\n")
    print("| grid | L | compile s | ms per frame (median) | Mshadow rays/s | RMSE | max error | RMSE on [0, 1] | report ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    for kind, side, c, image in rows:
        L = side * side
        ms = median_ms(samples[kind, side])
        rays = size * size * L / (ms / 1e3) / 1e6
        rmse = float(np.sqrt(np.mean((image - reference) ** 2)))
        err = float(np.abs(image - reference).max())
        shown = float(np.sqrt(np.mean((np.clip(image, 0, 1) - np.clip(reference, 0, 1)) ** 2)))
        print(f"| {kind} | {L} | {c:.2f} | {ms:.0f} | {rays:.0f} | {rmse:.2e} | {err:.2e} | {shown:.2e} | "
              f"{REPORT_MS[kind, L]} |")
    print()


def run_final(size: int, devices: int | None = None, min_weight: float | None = None) -> dict:
    """``jaxrt render --scene fig39`` at ``size`` in a fresh process: wall s, CPU s, peak GiB, devices."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "fig39.png")
        argv = ["render", "--scene", "fig39", "--width", str(size), "--height", str(size), "--out", out, "--no-cache"]
        if devices:
            argv += ["--devices", str(devices)]
        if min_weight is not None:
            argv += ["--min-weight", repr(min_weight)]
        print("  jaxrt " + " ".join(a if a != out else "/tmp/fig39.png" for a in argv), flush=True)
        code = (
            "import sys\n"
            f"argv = {argv!r}\n"
            "from jaxrt.cli import main\n"
            "code = main(argv)\n"
            "import jax\n"
            "hwm = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM'))\n"
            "print(f'PEAK_KB {hwm} DEVICES {len(jax.devices())}')\n"
            "sys.exit(code)\n"
        )
        print(" ", load(), flush=True)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        seconds = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        print(" ", load(), flush=True)
        words = next(line.split() for line in proc.stdout.splitlines() if line.startswith("PEAK_KB"))
        return {"size": size, "wall": seconds, "cpu": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
                "peak": int(words[1]) / 2**20, "devices": int(words[3]), "exit": proc.returncode}


def final(size: int, devices: int | None) -> None:
    r = run_final(size, devices)
    print()
    print("| scene | size | host devices | wall s (process, compile included) | CPU s | peak RSS GiB | exit |")
    print("|---|---|---|---|---|---|---|")
    print(f"| fig39 (256 jittered lights, 20 bounces, jittered 16x AA on edges) | {size}x{size} | {r['devices']} | "
          f"{r['wall']:.0f} | {r['cpu']:.0f} | {r['peak']:.2f} | {r['exit']} |")


def early_termination(size: int, repeats: int = 2) -> None:
    """fig39 through ``render_tiles`` (the CLI's path, no progress bar) with
    min_weight 1e-4 and 0: first call (compile included), then the median of
    ``repeats`` warm calls, and the CPU time of a warm call."""
    base = jaxrt.get_preset("fig39", size, size)
    rows = []
    for w in (1e-4, 0.0):
        settings = base.settings.replace(min_weight=w)
        run = lambda: np.asarray(jaxrt.render_tiles(base.scene, base.camera, settings, progress=False))  # noqa: E731
        print(f"  min_weight={w:g} ...", load(), flush=True)
        start = time.perf_counter()
        image = run()
        first = time.perf_counter() - start
        warm, cpu = [], []
        for _ in range(repeats):
            start, c0 = time.perf_counter(), time.process_time()
            run()
            warm.append(time.perf_counter() - start)
            cpu.append(time.process_time() - c0)
        rows.append((w, first, float(np.median(warm)), float(np.median(cpu)), image))
    print(" ", load())
    print()
    print("| scene | size | min_weight | first call s (compile included) | warm s (median) | warm CPU s | max diff from min_weight 0 |")
    print("|---|---|---|---|---|---|---|")
    ref = rows[1][4]
    for w, first, warm, cpu, image in rows:
        print(f"| fig39 | {size}x{size} | {w:g} | {first:.1f} | {warm:.1f} | {cpu:.1f} | {np.abs(image - ref).max():.2e} |")
    print(f"\nwithout / with min_weight (warm): {rows[1][2] / rows[0][2]:.1f}x wall, {rows[1][3] / rows[0][3]:.1f}x CPU")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--reference-side", type=int, default=64)
    parser.add_argument("--final", action="store_true")
    parser.add_argument("--final-size", type=int, default=2000)
    parser.add_argument("--devices", type=int, default=None, help="with --final: host devices for the CLI")
    parser.add_argument("--early-termination", type=int, default=None, metavar="SIZE",
                        help="fig39 at SIZE x SIZE with min_weight 1e-4 and 0")
    args = parser.parse_args()
    header("soft shadows (report §11)")
    print(load(), "\n")
    if args.early_termination:
        early_termination(args.early_termination)
    elif args.final:
        final(args.final_size, args.devices)
    else:
        grids(args.size, args.repeats, args.reference_side)


if __name__ == "__main__":
    main()
