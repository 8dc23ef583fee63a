"""Cold and from-cache compile time of every preset, each in fresh processes.

    python benchmarks/compile_times.py                         # all presets, 64 x 64
    python benchmarks/compile_times.py --presets cornell,fig29 --runs 3
    python benchmarks/compile_times.py --checkout /tmp/jaxrt-ab-30e9b56 --out benchmarks/results/x.md

Per preset, at its own settings but a ``--size`` squared image, four fresh
processes one after the other (``--jobs N`` runs N presets at once: quicker,
but the times then disturb each other):

* **cold**: persistent compilation cache off (``JAXRT_CACHE_DIR=off``): the
  first ``jaxrt.render`` call minus the second (trace + lower + compile);
* **lower / XLA compile**: ``jax.jit(jaxrt.render_image).lower(...)`` and
  ``.compile()`` timed apart, cache off (its own process, so nothing is
  shared with the cold run's in-memory caches);
* **from cache**: one process fills a fresh cache folder, a second one's
  first call minus its second call (trace + lower + cache load);
* **frame**: the cold process's second call (one frame, for scale).

With ``--runs N`` each is the median of N. ``--checkout DIR`` runs the
children in DIR with ``PYTHONPATH=DIR`` (each child's ``jaxrt.__file__`` is
checked), so two checkouts can be compared. Unless ``--no-size-check``, the
cornell preset is also timed cold at 500 x 500 (compile time should hardly
depend on the image size). The load average is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from ab import REPO, describe, load, machine_line  # noqa: E402

CHILD = r"""
import json, sys, time
mode, name, w, h, cache = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
import jaxrt  # before jax: it sets XLA_FLAGS
import jax, jax.numpy as jnp
if cache != "off":
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
p = jaxrt.get_preset(name, w, h)
out = {"jaxrt": jaxrt.__file__, "jax": jax.__version__}
if mode == "lower":
    f = jax.jit(jaxrt.render_image, static_argnames="settings")
    t0 = time.perf_counter()
    lowered = f.lower(p.scene, p.camera, p.settings, jnp.asarray(0, jnp.uint32))
    t1 = time.perf_counter()
    lowered.compile()
    out.update(lower=t1 - t0, compile=time.perf_counter() - t1)
else:
    def frame():
        t, c = time.perf_counter(), time.process_time()
        jax.block_until_ready(jaxrt.render(p.scene, p.camera, p.settings))
        return time.perf_counter() - t, time.process_time() - c
    (first, cpu1), (second, cpu2) = frame(), frame()
    out.update(first=first, second=second, compile=first - second, cpu=cpu1 - cpu2)
print("RESULT " + json.dumps(out))
"""


def child(root: Path, mode: str, name: str, size: int, cache: str = "off") -> dict:
    """One fresh process in ``root`` (cwd and PYTHONPATH, so its jaxrt is imported)."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(PYTHONPATH=str(root), JAXRT_CACHE_DIR="off", JAX_PLATFORMS=env.get("JAX_PLATFORMS", "cpu"))
    cmd = [sys.executable, "-c", CHILD, mode, name, str(size), str(size), cache]
    out = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=3600)
    if out.returncode:
        raise RuntimeError(f"{name} {mode} failed ({out.returncode}):\n{out.stderr[-3000:]}")
    result = json.loads(out.stdout.rsplit("RESULT ", 1)[1])
    if not Path(result["jaxrt"]).resolve().is_relative_to(root):
        raise RuntimeError(f"{name} {mode}: imported {result['jaxrt']}, not {root}'s jaxrt")
    return result


def measure(root: Path, name: str, size: int, runs: int, lower: bool = True) -> dict:
    rows = []
    for _ in range(runs):
        cold = child(root, "cold", name, size)
        low = child(root, "lower", name, size) if lower else {"lower": float("nan"), "compile": float("nan")}
        with tempfile.TemporaryDirectory(prefix="jaxrt-cc-") as cache:
            child(root, "fill", name, size, cache)
            entries = len(os.listdir(cache))
            warm = child(root, "warm", name, size, cache)
        rows.append(dict(cold=cold["compile"], frame=cold["second"], lower=low["lower"], xla=low["compile"],
                         cached=warm["compile"], cold_cpu=cold["cpu"], cached_cpu=warm["cpu"], entries=entries, jax=cold["jax"], jaxrt=cold["jaxrt"]))
    result = {k: float(np.median([r[k] for r in rows])) for k in ("cold", "frame", "lower", "xla", "cached", "cold_cpu", "cached_cpu")}
    print(f"  {name}: cold {result['cold']:.2f} s, from cache {result['cached']:.2f} s", file=sys.stderr, flush=True)
    return {**result, "entries": rows[0]["entries"], "jax": rows[0]["jax"], "jaxrt": rows[0]["jaxrt"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", default=None, help="comma-separated (default: all of jaxrt.PRESETS)")
    parser.add_argument("--size", type=int, default=64, help="image width = height (default 64)")
    parser.add_argument("--runs", type=int, default=1, help="fresh processes per measurement, median (default 1)")
    parser.add_argument("--jobs", type=int, default=1, help="presets at once (default 1; >1 disturbs the times)")
    parser.add_argument("--checkout", default=str(REPO), help="the checkout whose jaxrt is timed (default this one)")
    parser.add_argument("--no-size-check", action="store_true", help="skip cornell at 500 x 500")
    parser.add_argument("--no-lower", action="store_true", help="skip the lower / XLA compile split (a third less time)")
    parser.add_argument("--out", default=None, help="also write the Markdown here")
    args = parser.parse_args()
    root = Path(args.checkout).resolve()
    if args.presets:
        names = args.presets.split(",")
    else:
        listing = "import jaxrt; print(','.join(jaxrt.PRESETS))"
        names = subprocess.run([sys.executable, "-c", listing], cwd=root, env={**os.environ, "PYTHONPATH": str(root)},
                               capture_output=True, text=True, check=True).stdout.strip().split(",")

    lines = ["# Compile time per preset", f"command: python {' '.join(sys.argv)}", f"machine: {machine_line()}",
             f"checkout: {describe(root)}", f"load average before: {load()}"]
    print("\n".join(lines), file=sys.stderr, flush=True)
    with ThreadPoolExecutor(max(1, args.jobs)) as pool:
        results = dict(zip(names, pool.map(lambda n: measure(root, n, args.size, args.runs, not args.no_lower), names)))
    first = next(iter(results.values()))
    lines.insert(4, f"jax {first['jax']}, jaxrt from {first['jaxrt']}")
    lines += [f"load average after presets: {load()}", ""]
    if args.jobs > 1:
        lines.append(f"**{args.jobs} presets timed at once: the times disturb each other.**\n")
    lines += [f"{args.size} x {args.size}, each preset's own settings; s = seconds, median of {args.runs} "
              "fresh process(es) per column; cold and from-cache are first call minus second call.", "",
              "CPU s: the process's CPU seconds over the same span (all threads; less disturbed by other work).", "",
              "| preset | cold compile s | from-cache s | cold CPU s | from-cache CPU s | lower s | XLA compile s | "
              "frame ms | cache files |",
              "|---|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        lines.append(f"| {name} | {r['cold']:.2f} | {r['cached']:.2f} | {r['cold_cpu']:.2f} | {r['cached_cpu']:.2f} | "
                     f"{r['lower']:.2f} | {r['xla']:.2f} | "
                     f"{r['frame'] * 1e3:.1f} | {r['entries']} |")
    total, cpu = (sum(r[k] for r in results.values()) for k in ("cold", "cold_cpu"))
    lines.append(f"\ncold compile summed over {len(results)} presets: {total:.1f} s ({cpu:.1f} CPU s)")
    if not args.no_size_check:
        big = [child(root, "cold", "cornell", 500) for _ in range(args.runs)]
        r = results["cornell"] if "cornell" in results else measure(root, "cornell", args.size, 1)
        small, small_cpu = r["cold"], r["cold_cpu"]
        med = lambda k: float(np.median([b[k] for b in big]))  # noqa: E731
        lines += ["", f"size check, cornell cold compile: {args.size} x {args.size} {small:.2f} s ({small_cpu:.2f} CPU s), "
                  f"500 x 500 {med('compile'):.2f} s ({med('cpu'):.2f} CPU s; frame {med('second') * 1e3:.1f} ms)"]
    lines.append(f"load average after: {load()}")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
