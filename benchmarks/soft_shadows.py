"""Soft shadows (report §11): time and error of uniform and jittered light grids,
and the final scene end to end.

    python benchmarks/soft_shadows.py                       # grids at 500 x 500
    python benchmarks/soft_shadows.py --size 250 --reference-side 32
    python benchmarks/soft_shadows.py --final               # fig39 at 2000 x 2000
    python benchmarks/soft_shadows.py --final --final-size 500

* For L = 16, 64, 256 (uniform: figs 31-33, jittered: figs 35-37): compile
  time, median ms per frame after warm-up, shadow rays per second (L per
  camera hit; every pixel of the box is a hit), RMSE and maximum error
  against a jittered L = 4096 (64 x 64) reference, beside the report's times.
  Linear errors are dominated by the ceiling right beside the opening, where
  point lights 1e-3 below the surface give a near-singular 1/r^2; the RMSE of
  the displayed values (clipped to [0, 1]) is given beside them.
* ``--final``: ``jaxrt render --scene fig39`` in a fresh process, progress
  bar on, with its wall time and peak resident memory (VmHWM).
"""

from __future__ import annotations

import argparse
import os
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
            c, compiled = compile_time(frame, scene, base.camera)
            image = np.asarray(compiled(scene, base.camera))
            rows.append((kind, side, c, image))
            calls[kind, side] = lambda compiled=compiled, scene=scene: compiled(scene, base.camera).block_until_ready()
    samples = time_in_turns(calls, repeats=repeats, rounds=2)
    print("| grid | L | compile s | ms per frame | Mshadow rays/s | RMSE | max error | RMSE on [0, 1] | report ms |")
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


def final(size: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "fig39.png")
        code = (
            "import resource, runpy, sys\n"
            f"sys.argv = ['jaxrt', 'render', '--scene', 'fig39', '--width', '{size}', '--height', '{size}', "
            f"'--out', {out!r}, '--no-cache']\n"
            "from jaxrt.cli import main\n"
            "code = main(sys.argv[1:])\n"
            "hwm = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM'))\n"
            "print(f'PEAK_KB {hwm}')\n"
            "sys.exit(code)\n"
        )
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        seconds = time.perf_counter() - start
        peak = next(int(line.split()[1]) for line in proc.stdout.splitlines() if line.startswith("PEAK_KB"))
        print(f"| scene | size | wall s (process) | peak RSS GiB | exit |")
        print("|---|---|---|---|---|")
        print(f"| fig39 (256 jittered lights, 20 bounces) | {size}x{size} | {seconds:.0f} | {peak / 2**20:.2f} | {proc.returncode} |")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--reference-side", type=int, default=64)
    parser.add_argument("--final", action="store_true")
    parser.add_argument("--final-size", type=int, default=2000)
    args = parser.parse_args()
    header("soft shadows (report §11)")
    if args.final:
        final(args.final_size)
    else:
        grids(args.size, args.repeats, args.reference_side)


if __name__ == "__main__":
    main()
