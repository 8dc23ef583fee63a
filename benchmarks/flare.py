"""Lens flare (jaxrt.flare) and the water preset's normal map: what each costs against a Whitted frame.

    flock /tmp/jaxrt-bench.lock python benchmarks/flare.py               # 500 x 500, water and fig17
    python benchmarks/flare.py --size 128 --repeats 2 --downsample 2

The issue asks for the time per frame of the ``water`` preset at 500 x 500
with and without the normal map and the flare. Rows, timed in turns
(``time_in_turns``, ``repeats`` back to back per round):

* the ``water`` frame (Whitted, the Gerstner normal map), the same scene with
  the normal map taken off (``textures=None``: flat water), and ``fig17``
  (glass and mirrors, the cheapest Whitted frame of the report) for scale;
* :func:`jaxrt.flare.lens_flare` with its defaults on the water frame, at each
  ``--downsample``.

Kernel construction (NumPy, once per frame size and static parameters,
cached) and compilation are timed apart. Error columns: the flux change per
channel (the pass must move light, not make it), and the L1 distance of the
flare's change to the frame (output - input) from that at ``downsample=1``,
over the L1 of the latter (what the coarser grid loses). The medians and
the ratios are printed with the load average (the machine is shared).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("JAXRT_CACHE_DIR", "off")  # compile times must be real compiles

import jaxrt  # noqa: E402  (sets XLA flags before JAX starts)
import jax  # noqa: E402
import numpy as np  # noqa: E402
from _harness import header, median_ms, source_state, time_in_turns  # noqa: E402

from jaxrt.flare import Flare, flare_kernels, lens_flare  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--downsample", type=int, nargs="+", default=[1, 2, 4], help="flare resolutions to compare")
    args = ap.parse_args()
    header("lens flare pass and normal map against Whitted frames")
    print(f"source: {source_state()}; load average at start: {os.getloadavg()[0]:.2f}")
    water, fig17 = (jaxrt.get_preset(n, args.size, args.size) for n in ("water", "fig17"))
    frames = {"water frame (normal map)": (water, water.scene),
              "water frame, flat (no normal map)": (water, water.scene.replace(textures=None)),
              "fig17 frame": (fig17, fig17.scene)}
    calls, images = {}, {}
    for name, (p, scene) in frames.items():
        render = jax.jit(lambda s, c, p=p: jaxrt.render(s, c, p.settings))
        t0 = time.perf_counter()
        images[name] = render(scene, p.camera).block_until_ready()
        print(f"{name} {args.size}x{args.size}, integrator {p.settings.integrator}: "
              f"first call (compile + run) {time.perf_counter() - t0:.2f} s")
        calls[name] = lambda render=render, scene=scene, p=p: render(scene, p.camera).block_until_ready()
    frame = images["water frame (normal map)"]
    f_in = np.asarray(frame, np.float64).sum((0, 1))
    flux, change = {}, {}
    for d in args.downsample:
        flare = Flare(downsample=d)
        t0 = time.perf_counter()
        flare_kernels(flare, -(-args.size // d), -(-args.size // d))
        t_kernels = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = lens_flare(frame, flare).block_until_ready()
        print(f"flare downsample={d}: kernels (NumPy, cached) {t_kernels:.2f} s, "
              f"first call (compile + run) {time.perf_counter() - t0:.2f} s")
        flux[d] = (np.asarray(out, np.float64).sum((0, 1)) - f_in) / f_in
        change[d] = np.asarray(out, np.float64) - np.asarray(frame, np.float64)
        calls[f"flare downsample={d}"] = lambda flare=flare: lens_flare(frame, flare).block_until_ready()
    cpu = {}
    samples = time_in_turns(calls, repeats=args.repeats, rounds=args.rounds, cpu=cpu)
    base = "water frame (normal map)"
    frame_ms, frame_cpu = median_ms(samples[base]), float(np.median(cpu[base])) * 1e3
    print(f"\nratios against the {base}")
    print("| pass | median ms | / water frame | CPU ms per call | / water frame (CPU) | flux error per channel "
          "| L1 of the flare's change vs downsample 1 |")
    print("|---|---|---|---|---|---|---|")
    for name in calls:
        ms, c = median_ms(samples[name]), float(np.median(cpu[name])) * 1e3
        err = dist = ""
        if name.startswith("flare"):
            d = int(name.rsplit("=", 1)[1])
            err = np.array2string(flux[d], precision=1)
            if 1 in change:
                dist = f"{np.abs(change[d] - change[1]).sum() / np.abs(change[1]).sum():.2%}"
        print(f"| {name} | {ms:.1f} | {ms / frame_ms:.1%} | {c:.1f} | {c / frame_cpu:.1%} | {err} | {dist} |")
    print(f"bright pixels of the water frame (luminance > 1): {int((np.asarray(frame) @ [0.2126, 0.7152, 0.0722] > 1).sum())}")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
