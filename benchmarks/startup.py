"""Cold and warm start of ``jaxrt render`` for the default scene (issue 6, item 4; issue 20).

    python benchmarks/startup.py [--runs 3] [--size 500]
    python benchmarks/startup.py --variant main=/tmp/main --variant this=. --variant this+ml_dtypes-0.6=.:/tmp/mld

Cold: a fresh process with an empty persistent compilation cache (so it
compiles). Warm: a fresh process with the cache the cold run filled. Each is
the wall time of the whole command (Python start, ``import jax``, tracing,
compile or cache load, render, PNG), median of ``--runs``; the CPU seconds
of the child (user + system, all threads) are beside it, less disturbed by
other work on a shared machine. A third row runs with the cache off
(``--no-cache``) for comparison.

``--variant NAME=DIR[:PATH]`` (repeatable) times the checkout ``DIR``
(``PYTHONPATH=DIR``, run in ``DIR``), with ``PATH`` put before it on
``PYTHONPATH`` when given (e.g. a folder with another version of a
dependency). The variants' runs alternate within each round, so they are
compared side by side. Without ``--variant`` the ``jaxrt`` on the inherited
``PYTHONPATH`` is timed.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _harness import header  # noqa: E402


def run(cache_dir: str | None, size: int, out: str, root: str | None = None, extra: str | None = None):
    """One ``jaxrt render`` in a fresh process: (wall s, child CPU s)."""
    env = dict(os.environ)
    if root is not None:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (extra, root) if p)
    args = ["-m", "jaxrt.cli", "render", "--scene", "cornell", "--width", str(size), "--height", str(size),
            "--out", out, "--no-progress"]
    if cache_dir is None:
        args.append("--no-cache")
    else:
        env["JAXRT_CACHE_DIR"] = cache_dir
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], env=env, check=True, capture_output=True, cwd=root)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def parse_variant(text: str):
    name, _, spec = text.partition("=")
    root, _, extra = spec.partition(":")
    return name, os.path.abspath(root), (os.path.abspath(extra) if extra else None)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--size", type=int, default=500)
    parser.add_argument("--variant", action="append", default=[], help="NAME=DIR[:PATH], repeatable")
    args = parser.parse_args()
    header("start-up of `jaxrt render --scene cornell`")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    variants = [parse_variant(v) for v in args.variant] or [("jaxrt", None, None)]
    kinds = ("cold (empty cache)", "warm (cache filled)", "no cache")
    rows = {(v[0], k): [] for v in variants for k in kinds}
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "c.png")
        for k in range(args.runs):
            for name, root, extra in variants:
                cache = os.path.join(tmp, f"cache-{name}-{k}")
                rows[name, kinds[0]].append(run(cache, args.size, out, root, extra))
                rows[name, kinds[1]].append(run(cache, args.size, out, root, extra))
                rows[name, kinds[2]].append(run(None, args.size, out, root, extra))
    for name, root, extra in variants:
        if root is not None:
            print(f"- {name}: PYTHONPATH={os.pathsep.join(p for p in (extra, root) if p)}")
    print(f"\n| variant | start | median s | CPU s | runs s ({args.size}x{args.size}) |")
    print("|---|---|---|---|---|")
    for (name, kind), t in rows.items():
        wall, cpu = np.array(t).T
        print(f"| {name} | {kind} | {np.median(wall):.2f} | {np.median(cpu):.2f} | {', '.join(f'{x:.2f}' for x in wall)} |")
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
