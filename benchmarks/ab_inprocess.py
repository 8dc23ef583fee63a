"""A/B in one process: a base commit's jaxrt, imported as ``jaxrt_base``, against this tree's.

    python benchmarks/ab_inprocess.py --base 30e9b56 fig14 fig16 fig29 fig37 "cornell aa=jittered:16:all"

Both programs are compiled in the same process and called in turns (one
warm-up call, then one timed call, per round), so load and CPU frequency
drift hit both alike: on a shared 2-core machine whose frame times vary 2x
between processes this holds a ratio to a few per cent where separate
processes (``benchmarks/ab.py``) cannot. The base package is the
``jaxrt/`` folder of ``git worktree`` REV (made at /tmp/jaxrt-ab-<sha> if
missing) copied to a temporary folder as ``jaxrt_base``; its modules import
each other relatively, so it runs as it did. Prints the command, the
machine, and per case the medians, their ratio and the largest pixel
difference of the two images.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import jaxrt  # noqa: E402  (first: it sets XLA flags before JAX starts)
import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(REPO / "benchmarks"))
from ab import checkout, load, machine_line  # noqa: E402


def base_package(rev: str) -> object:
    src = checkout(rev) / "jaxrt"
    dest = Path(tempfile.mkdtemp(prefix="jaxrt-base-"))
    shutil.copytree(src, dest / "jaxrt_base")
    sys.path.insert(0, str(dest))
    import jaxrt_base

    return jaxrt_base


def case(spec: str, mods: dict, size: int, rounds: int) -> str:
    name, *sets = spec.split()
    changes = dict(kv.split("=", 1) for kv in sets)
    fns = {}
    for tag, mod in mods.items():
        p = mod.get_preset(name, size, size)
        s = p.settings.replace(**changes)
        f = jax.jit(lambda sc, c, mod=mod, s=s: mod.render_image(sc, c, s)).lower(p.scene, p.camera).compile()
        fns[tag] = (f, p)
    times = {tag: [] for tag in fns}
    for _ in range(rounds):
        for tag, (f, p) in fns.items():
            jax.block_until_ready(f(p.scene, p.camera))
            t = time.perf_counter()
            jax.block_until_ready(f(p.scene, p.camera))
            times[tag].append(time.perf_counter() - t)
    a, b = (np.asarray(f(p.scene, p.camera)) for f, p in fns.values())
    base, head = (np.median(times[t]) * 1e3 for t in fns)
    return f"| {spec} | {size} | {base:.2f} | {head:.2f} | {head / base:.3f} | {np.abs(a - b).max():.1e} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", required=True)
    parser.add_argument("--size", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("cases", nargs="+", help='a preset, or "preset key=value ..." for Settings changes')
    args = parser.parse_args()
    mods = {"base": base_package(args.base), "head": jaxrt}
    print("command: python " + " ".join(sys.argv))
    print(f"machine: {machine_line()}; load average before: {load()}")
    print(f"base: {args.base} ({mods['base'].__file__}); head: {jaxrt.__file__} at "
          + subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True,
                           text=True).stdout.strip())
    print(f"\n{args.rounds} rounds, base and head in turns; ms per frame (median)\n")
    print("| case | size | base ms | head ms | head/base | max pixel difference |")
    print("|---|---|---|---|---|---|")
    for spec in args.cases:
        print(case(spec, mods, args.size, args.rounds), flush=True)
    print(f"\nload average after: {load()}")


if __name__ == "__main__":
    os.environ.setdefault("JAXRT_CACHE_DIR", "off")
    main()
