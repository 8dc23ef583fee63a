"""Cold and warm start of ``jaxrt render`` for the default scene (issue 6, item 4).

    python benchmarks/startup.py [--runs 3] [--size 500]

Cold: a fresh process with an empty persistent compilation cache (so it
compiles). Warm: a fresh process with the cache the cold run filled. Each is
the wall time of the whole command (Python start, ``import jax``, tracing,
compile or cache load, render, PNG), median of ``--runs``. A third row runs
with the cache off (``--no-cache``) for comparison.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _harness import header  # noqa: E402


def run(cache_dir: str | None, size: int, out: str) -> float:
    env = dict(os.environ)
    args = ["-m", "jaxrt.cli", "render", "--scene", "cornell", "--width", str(size), "--height", str(size),
            "--out", out, "--no-progress"]
    if cache_dir is None:
        args.append("--no-cache")
    else:
        env["JAXRT_CACHE_DIR"] = cache_dir
    start = time.perf_counter()
    subprocess.run([sys.executable, *args], env=env, check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--size", type=int, default=500)
    args = parser.parse_args()
    header("start-up of `jaxrt render --scene cornell`")
    rows = {"cold (empty cache)": [], "warm (cache filled)": [], "no cache": []}
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "c.png")
        for k in range(args.runs):
            cache = os.path.join(tmp, f"cache{k}")
            rows["cold (empty cache)"].append(run(cache, args.size, out))
            rows["warm (cache filled)"].append(run(cache, args.size, out))
            rows["no cache"].append(run(None, args.size, out))
    print(f"| start | median s | runs ({args.size}x{args.size}) |")
    print("|---|---|---|")
    for name, t in rows.items():
        print(f"| {name} | {np.median(t):.2f} | {', '.join(f'{x:.2f}' for x in t)} |")


if __name__ == "__main__":
    main()
