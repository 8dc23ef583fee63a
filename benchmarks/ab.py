"""A/B: the same benchmark in two checkouts, runs taking turns (A B A B ...).

    python benchmarks/ab.py --base 30e9b56 --rounds 5 --preset cornell --width 64 --height 64
    python benchmarks/ab.py --base 30e9b56 --preset fig29 --set max_bounces=5 --set aa=none
    python benchmarks/ab.py --base 30e9b56 --head /tmp/other-tree -- python benchmarks/startup.py --runs 1

The base is a ``git worktree add --detach`` of REV at /tmp/jaxrt-ab-<sha>
(made if missing, reused otherwise); the head is the working tree this file
is in (uncommitted changes included), or ``--head DIR_OR_REV``. Every run is
a fresh process in that checkout's root with ``PYTHONPATH`` set to it, so
that checkout's ``jaxrt`` is imported (each side prints ``jaxrt.__file__``
once). A command after ``--`` runs as given (its script is that checkout's
copy); it may print lines ``AB name=<key> ms=<float>``, which are collected,
and its wall time is always kept as ``wall``. Without a command, ``--preset``
times ``jaxrt.render`` in the child: the first call (compile + trace + one
frame), one warm-up, then 7 calls; it prints the median (``render``), CPU ms
per frame (``render_cpu``, both threads) and ``compile`` (first call minus
the median). Output: the header, then per key the medians over rounds, their
ratio head/base and every round's value.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve()
REPO = HERE.parent.parent
AB_LINE = re.compile(r"^AB name=(\S+) ms=([-+0-9.eE]+|nan|inf)\s*$", re.M)


def machine_line() -> str:
    """CPU model, whether it has AVX-512, cores (no JAX in this process)."""
    model, flags = "unknown CPU", ""
    try:
        info = Path("/proc/cpuinfo").read_text()
        model = re.search(r"^model name\s*:\s*(.*)$", info, re.M).group(1)
        flags = re.search(r"^flags\s*:\s*(.*)$", info, re.M).group(1).split()
    except (OSError, AttributeError):
        pass
    avx = "avx512f" if "avx512f" in flags else "no avx512f"
    return f"{model}, {avx}, {os.cpu_count()} cores"


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def git(root: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, check=True).stdout.strip()


def checkout(spec: str) -> Path:
    """A directory as it is, or a revision's worktree /tmp/jaxrt-ab-<sha> (made once, then reused)."""
    if Path(spec).is_dir():
        return Path(spec).resolve()
    sha = git(REPO, "rev-parse", "--short", f"{spec}^{{commit}}")
    path = Path(f"/tmp/jaxrt-ab-{sha}")
    if not path.exists():
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(path), sha],
                       check=True, capture_output=True)
    elif not git(path, "rev-parse", "HEAD").startswith(git(REPO, "rev-parse", sha)):
        sys.exit(f"{path} exists but is not at {sha}: remove it (git worktree remove {path})")
    return path


def describe(root: Path) -> str:
    """Commit of a checkout and which jaxrt files differ from it."""
    try:
        head = git(root, "log", "-1", "--format=%h %s")
    except subprocess.CalledProcessError:
        return f"{root} (not a git checkout)"
    dirty = git(root, "status", "--porcelain", "--", "jaxrt").split()[1::2]
    return f"{root}: {head[:90]}" + (f" (uncommitted: {', '.join(dirty)})" if dirty else "")


def env_for(root: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(root), "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
    env.setdefault("JAXRT_CACHE_DIR", "off")  # compiles are real compiles
    return env


def jaxrt_file(root: Path) -> str:
    code = "import jaxrt; print(jaxrt.__file__)"
    out = subprocess.run([sys.executable, "-c", code], cwd=root, env=env_for(root), capture_output=True, text=True)
    if out.returncode:
        sys.exit(f"import jaxrt failed in {root}:\n{out.stderr[-2000:]}")
    return out.stdout.strip()


def run_once(root: Path, command: list[str]) -> dict[str, float]:
    """One run in ``root``: its AB values (ms), plus ``wall`` for a user command."""
    start = time.perf_counter()
    out = subprocess.run(command, cwd=root, env=env_for(root), capture_output=True, text=True)
    wall = (time.perf_counter() - start) * 1e3
    if out.returncode:
        sys.exit(f"run failed in {root} ({out.returncode}): {shlex.join(command)}\n{out.stderr[-3000:]}")
    used = re.search(r"^AB jaxrt=(.*)$", out.stdout, re.M)
    if used and not Path(used.group(1)).resolve().is_relative_to(root):
        sys.exit(f"the run in {root} imported {used.group(1)}")
    values = {name: float(ms) for name, ms in AB_LINE.findall(out.stdout)}
    return values if "--child" in command else {**values, "wall": wall}


def child(args) -> None:
    """The built-in timing, in the checkout's own jaxrt (imported before jax)."""
    import jaxrt
    import jax
    import dataclasses

    print(f"AB jaxrt={jaxrt.__file__}")
    p = jaxrt.get_preset(args.preset, args.width, args.height)
    changes = {}
    for item in args.set:
        key, value = item.split("=", 1)
        old = getattr(p.settings, key)
        if isinstance(old, bool):
            changes[key] = value.lower() in ("1", "true", "yes", "on")
        elif isinstance(old, (int, float)):
            changes[key] = float(value) if isinstance(old, float) else int(value)
        else:
            changes[key] = value
    settings = dataclasses.replace(p.settings, **changes)
    frame = lambda: jax.block_until_ready(jaxrt.render(p.scene, p.camera, settings))  # noqa: E731
    start = time.perf_counter()
    frame()
    first = time.perf_counter() - start
    frame()
    times, c0 = [], time.process_time()
    for _ in range(7):
        start = time.perf_counter()
        frame()
        times.append(time.perf_counter() - start)
    cpu = (time.process_time() - c0) / 7
    med = float(np.median(times))
    print(f"AB name=render ms={med * 1e3:.3f}\nAB name=render_cpu ms={cpu * 1e3:.3f}")
    print(f"AB name=compile ms={(first - med) * 1e3:.1f}")


def main() -> None:
    argv = sys.argv[1:]
    command = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", help="revision (or directory) to compare against")
    parser.add_argument("--head", default=str(REPO), help="directory or revision (default: this working tree)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--preset", help="built-in timing of jaxrt.render for this preset (no command)")
    parser.add_argument("--width", type=int)
    parser.add_argument("--height", type=int)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a Settings field")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return child(args)
    if not args.base or bool(command) == bool(args.preset):
        parser.error("give --base and either --preset or a command after --")
    if args.preset:
        command = [sys.executable, str(HERE), "--child", "--preset", args.preset]
        command += [f"--{k}={v}" for k in ("width", "height") if (v := getattr(args, k)) is not None]
        command += [f"--set={s}" for s in args.set]

    sides = {"base": checkout(args.base), "head": checkout(args.head)}
    print("# A/B")
    print(f"command: python {shlex.join(sys.argv)}")
    print(f"child: {shlex.join(command)}")
    print(f"machine: {machine_line()}")
    print(f"load average before: {load()}")
    for name, root in sides.items():
        print(f"{name}: {describe(root)}; jaxrt {jaxrt_file(root)}")
    samples = {name: {} for name in sides}
    for r in range(args.rounds):
        for name, root in sides.items():  # A B A B ...: drifts in load hit both
            for key, ms in run_once(root, command).items():
                samples[name].setdefault(key, []).append(ms)
        print(f"  round {r + 1}/{args.rounds} done (load {load()})", file=sys.stderr, flush=True)
    print(f"load average after: {load()}")
    print(f"\n{args.rounds} rounds, base and head taking turns; medians over rounds, ms\n")
    print("| key | base | head | head/base | base rounds | head rounds |")
    print("|---|---|---|---|---|---|")
    fmt = lambda xs: ", ".join(f"{x:.4g}" for x in xs)  # noqa: E731
    for key in dict.fromkeys([*samples["base"], *samples["head"]]):
        a, b = samples["base"].get(key, []), samples["head"].get(key, [])
        ma, mb = (float(np.median(x)) if x else float("nan") for x in (a, b))
        print(f"| {key} | {ma:.4g} | {mb:.4g} | {mb / ma:.3f} | {fmt(a)} | {fmt(b)} |")


if __name__ == "__main__":
    main()
