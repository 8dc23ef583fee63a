"""Lens flare (jaxrt.flare): the cost of the pass against the Whitted frame it post-processes.

    flock /tmp/jaxrt-bench.lock python benchmarks/flare.py               # 500 x 500, fig17 (Whitted)
    python benchmarks/flare.py --size 128 --repeats 2 --downsample 2

The frame is the ``fig17`` preset (glass and mirrors: the Whitted integrator)
rendered with ``jaxrt.render`` (one jit); the flare is
:func:`jaxrt.flare.lens_flare` with its defaults on that frame. Kernel
construction (NumPy, once per frame size and static parameters, cached) and
compilation are timed apart; the frame and the pass then take turns,
``repeats`` back to back per round (``time_in_turns``), and the medians and
their ratio are printed with the load average (the machine is shared). The
flux check (per-channel sums of input and output) is the error column: the
pass must move light, not make it.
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
    ap.add_argument("--scene", default="fig17")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--downsample", type=int, nargs="+", default=[1, 2, 4], help="flare resolutions to compare")
    args = ap.parse_args()
    header("lens flare pass against a Whitted frame")
    print(f"source: {source_state()}; load average at start: {os.getloadavg()[0]:.2f}")
    p = jaxrt.get_preset(args.scene, args.size, args.size)
    render = jax.jit(lambda s, c: jaxrt.render(s, c, p.settings))
    t0 = time.perf_counter()
    frame = render(p.scene, p.camera).block_until_ready()
    t_frame_compile = time.perf_counter() - t0
    print(f"{args.scene} {args.size}x{args.size}, integrator {p.settings.integrator}; "
          f"frame first call (compile + run) {t_frame_compile:.2f} s")
    calls = {"frame": lambda: render(p.scene, p.camera).block_until_ready()}
    errors = {}
    for d in args.downsample:
        flare = Flare(downsample=d)
        t0 = time.perf_counter()
        flare_kernels(flare, -(-args.size // d), -(-args.size // d))
        t_kernels = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = lens_flare(frame, flare).block_until_ready()
        print(f"flare downsample={d}: kernels (NumPy, cached) {t_kernels:.2f} s, "
              f"first call (compile + run) {time.perf_counter() - t0:.2f} s")
        f_in = np.asarray(frame, np.float64).sum((0, 1))
        errors[d] = (np.asarray(out, np.float64).sum((0, 1)) - f_in) / f_in
        calls[f"flare downsample={d}"] = lambda flare=flare: lens_flare(frame, flare).block_until_ready()
    cpu = {}
    samples = time_in_turns(calls, repeats=args.repeats, rounds=args.rounds, cpu=cpu)
    frame_ms = median_ms(samples["frame"])
    frame_cpu = float(np.median(cpu["frame"])) * 1e3
    print("| pass | median ms | / frame | CPU ms per call | / frame (CPU) | flux error per channel |")
    print("|---|---|---|---|---|---|")
    for name in calls:
        ms, c = median_ms(samples[name]), float(np.median(cpu[name])) * 1e3
        err = "" if name == "frame" else np.array2string(errors[int(name.rsplit("=", 1)[1])], precision=1)
        print(f"| {name} | {ms:.1f} | {ms / frame_ms:.1%} | {c:.1f} | {c / frame_cpu:.1%} | {err} |")
    print(f"bright pixels (luminance > 1): {int((np.asarray(frame) @ [0.2126, 0.7152, 0.0722] > 1).sum())}")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
