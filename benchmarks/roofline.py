"""What this CPU's vector units do, for the roofline of docs/performance.md (issue 20).

    flock /tmp/jaxrt-bench.lock python benchmarks/roofline.py [--rounds 5]

Two measured throughputs, both threads of the process:

* **sgemm**: NumPy's float32 matrix product (OpenBLAS's AVX-512 kernel),
  2048 x 2048 x 2048, ``2 n^3`` FLOPs (an FMA is two): the most this machine
  gives a float32 program, the ceiling of the roofline.
* **XLA elementwise FMA**: a jitted fused loop of 64 dependent ``x * a + b``
  per element over 2^20 float32 (4 MiB: in L2 per core, so it measures the
  vector units, not memory), 2 x 64 FLOPs per element: what XLA:CPU's code
  reaches on straight-line float32 arithmetic like the ray tests'.

Then the work of one ray-triangle test, counted from ``jaxrt/shapes/triangle.py``
(``mt_test``): 19 arithmetic operations with a shared ray origin (camera
rays), 45 for rays of their own (shadow and bounce rays), plus about 6
compares and selects (inside, the nearer-t update) either way. Each counts
one lane operation (a multiply or add XLA may fuse into an FMA counts two
FLOPs, so FLOP rates below are lane-operation rates when halved).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
import jaxrt  # noqa: E402,F401  (XLA flags before JAX starts)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from _harness import header  # noqa: E402

#: lane operations per ray-triangle test of mt_test (arithmetic + compares/selects)
OPS_SHARED, OPS_GENERAL, OPS_COMPARE = 19, 45, 6


def best(fn, rounds: int) -> float:
    fn()
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), float(min(times))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    header("float32 throughput for the roofline")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    n = 2048
    a = np.random.default_rng(0).standard_normal((n, n), dtype=np.float32)
    b = np.random.default_rng(1).standard_normal((n, n), dtype=np.float32)
    med, low = best(lambda: a @ b, args.rounds)
    sgemm = 2 * n**3 / low / 1e9
    print(f"sgemm {n}^3: median {med * 1e3:.1f} ms, best {low * 1e3:.1f} ms -> {2 * n**3 / med / 1e9:.0f} GFLOP/s median, "
          f"{sgemm:.0f} best")

    steps = 64
    coef = jnp.asarray(np.linspace(0.99, 1.01, steps, dtype=np.float32))

    @jax.jit
    def chain(x):
        for k in range(steps):  # unrolled: one fusion of 64 dependent FMAs per element
            x = x * coef[k] + 1e-3
        return x

    x = jnp.asarray(np.random.default_rng(2).uniform(0, 1, 1 << 20).astype(np.float32))
    med, low = best(lambda: chain(x).block_until_ready(), max(args.rounds, 20))
    flops = 2 * steps * x.size
    xla = flops / low / 1e9
    print(f"XLA fused FMA chain, 2^20 x {steps}: median {med * 1e3:.2f} ms, best {low * 1e3:.2f} ms -> "
          f"{flops / med / 1e9:.0f} GFLOP/s median, {xla:.0f} best")
    print()
    print("| ceiling | GFLOP/s (best) | lane Gops/s (FMA = 1 op) | ray-triangle tests/s, shared origin "
          f"({OPS_SHARED}+{OPS_COMPARE} ops) | tests/s, own origin ({OPS_GENERAL}+{OPS_COMPARE} ops) |")
    print("|---|---|---|---|---|")
    for name, g in (("sgemm (OpenBLAS)", sgemm), ("XLA elementwise FMA", xla)):
        lane = g / 2
        print(f"| {name} | {g:.0f} | {lane:.0f} | {lane / (OPS_SHARED + OPS_COMPARE):.2f} G | "
              f"{lane / (OPS_GENERAL + OPS_COMPARE):.2f} G |")
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
