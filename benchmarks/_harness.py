"""Shared benchmark plumbing: the machine, back-to-back timing, peak memory.

Every benchmark prints the command that ran it and the machine, compiles
first (timed apart), warms up, then times back-to-back calls and reports the
median; variants are timed in turns within one run so their ratio holds on a
shared machine.
"""

from __future__ import annotations

import os
import platform
import shlex
import subprocess
import sys
import time

import numpy as np


def machine() -> str:
    """CPU model, cores, Python, jax/jaxlib versions and the device jax uses."""
    import jax

    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu} ({vector_width()}), {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"jax {jax.__version__}, device {jax.devices()[0].device_kind}"
    )


def vector_width() -> str:
    """The widest x86 vector extension the CPU reports (results differ between them)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next(line.split(":", 1)[1].split() for line in f if line.startswith("flags"))
    except (OSError, StopIteration):
        return "vector width unknown"
    for flag, name in (("avx512f", "AVX-512, 512-bit"), ("avx2", "AVX2, 256-bit"), ("sse2", "SSE2, 128-bit")):
        if flag in flags:
            return name
    return "no x86 vector flags"


def header(title: str) -> None:
    print(f"# {title}")
    print(f"command: python {' '.join(shlex.quote(a) for a in sys.argv)}")
    print(f"machine: {machine()}")
    print()


def compile_time(fn, *args) -> tuple[float, object]:
    """Lower and compile ``fn`` (a jitted callable) for ``args``: ``(seconds, compiled)``."""
    start = time.perf_counter()
    compiled = fn.lower(*args).compile()
    return time.perf_counter() - start, compiled


def time_in_turns(calls: dict, repeats: int = 5, rounds: int = 3, cpu: dict | None = None) -> dict[str, list[float]]:
    """Seconds per call for each ``name -> zero-argument callable`` (blocking),
    after one warm-up each, ``repeats`` back to back, variants taking turns
    (each batch after one untimed call, so the thread pool is awake).

    ``cpu``, if given, receives per name the process's CPU seconds per call of
    each round (both threads; what a shared machine disturbs least)."""
    samples = {name: [] for name in calls}
    if cpu is not None:
        cpu.update({name: [] for name in calls})
    for fn in calls.values():
        fn()
    for _ in range(rounds):
        for name, fn in calls.items():
            fn()
            c0 = time.process_time()
            for _ in range(repeats):
                start = time.perf_counter()
                fn()
                samples[name].append(time.perf_counter() - start)
            if cpu is not None:
                cpu[name].append((time.process_time() - c0) / repeats)
    return samples


def median_ms(samples) -> float:
    return float(np.median(samples)) * 1e3


def run_child(code: str, env: dict | None = None, taskset: str | None = None, timeout: float = 1800) -> str:
    """Run ``python -c code`` in a fresh process (optionally pinned with taskset); its stdout."""
    cmd = [sys.executable, "-c", code]
    if taskset:
        cmd = ["taskset", "-c", taskset, *cmd]
    out = subprocess.run(cmd, env={**os.environ, **(env or {})}, capture_output=True, text=True, timeout=timeout)
    if out.returncode:
        raise RuntimeError(f"child failed ({out.returncode}):\n{out.stderr[-3000:]}")
    return out.stdout


def peak_rss_mb() -> float:
    """This process's resident-set high-water mark (VmHWM), in MiB."""
    with open("/proc/self/status") as f:
        kb = next(int(line.split()[1]) for line in f if line.startswith("VmHWM"))
    return kb / 1024


def source_state() -> str:
    """The commit measured, and which jaxrt files differ from it (the tree may be shared)."""
    import pathlib

    import jaxrt

    root = pathlib.Path(jaxrt.__file__).parent.parent
    git = lambda *args: subprocess.run(["git", *args], cwd=root, capture_output=True, text=True)  # noqa: E731
    head = git("rev-parse", "--short", "HEAD")
    if head.returncode:
        return f"{root} (not a git checkout; {os.environ.get('JAXRT_SOURCE', 'commit unknown')})"
    dirty = git("status", "--porcelain", "--", "jaxrt").stdout.split()[1::2]
    return f"commit {head.stdout.strip()}" + (f", uncommitted changes in {', '.join(dirty)}" if dirty else "")
