"""Time the report's figures: compile time, ms per frame, Mrays/s, error, peak memory.

    python benchmarks/report_figures.py                      # figs 2, 13, 14, 15 at 500 x 500
    python benchmarks/report_figures.py --size 256 --rounds 2 --repeats 5 --no-memory
    python benchmarks/report_figures.py --ablation           # docs/performance.md's table
    python benchmarks/report_figures.py --sweep              # kernel knobs (group size, packing)

Every row is one frame function compiled once (the persistent compilation
cache is off, so the compile time is honest) and then run back to back: after
a warm-up call, ``--repeats`` calls in a row, and that for ``--rounds``
rounds, all rows taking turns within each round. The machine is shared, so
absolute medians are noisy; rows timed in the same run are comparable.

* **ms**: median over all timed calls; **best** the fastest round's median;
  **CPU ms**: this process's CPU time per frame (both threads together), the
  median over rounds. CPU time hardly depends on what else the machine runs,
  so it compares rows even when other work takes cores (then wall time
  approaches CPU time; on an idle machine it is about half of it).
* **Mrays/s**: rays traced per frame over the median: one camera ray per
  pixel plus, with shadows, one shadow ray per pixel (every pixel's shadow
  ray is traced; a miss is not skipped by a SIMD kernel).
* **error**: against the plain kernel's image (vmap of the one-ray reference
  functions of ``jaxrt.geometry``) with the same triangle method: the largest
  absolute difference of a pixel's channels, and the share of pixels that
  differ by more than 1e-3 (pixels on an edge or a shadow boundary where the
  two kernels round a tie differently).
* **report**: the times the report gives (fig. 15 only: 930 ms with the
  matrix inverse, 360 ms with Möller-Trumbore; its machine and build are not
  known).

Peak memory is the resident set's high-water mark (``VmHWM``) of a fresh
process that renders fig. 14 at each ``--memory-sizes`` with the fast kernel.

To add a figure, add a row to ``FIGURES``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAXRT_CACHE_DIR", "off")  # compile times must be real compiles

import jaxrt  # noqa: E402  (first: it sets XLA_FLAGS before JAX starts)
import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxrt import accel, shading, vec  # noqa: E402
from jaxrt.render import render_image  # noqa: E402

_render_module = importlib.import_module("jaxrt.render")


# --------------------------------------------------------------------------
# What to time
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Figure:
    """A report figure: the preset that renders it and what the report says about it.

    Attributes:
      preset: name in ``jaxrt.PRESETS`` (scene, camera, settings).
      report_ms: the report's own time per frame by triangle method, if it gives one.
      plain: also time the plain kernel (slow: about half a second a frame).
    """

    preset: str
    report_ms: dict = field(default_factory=dict)
    plain: bool = False


#: Figure -> how to benchmark it. Later figures (mirrors, glass, soft shadows)
#: add a row here.
FIGURES: dict[str, Figure] = {
    "fig02": Figure("fig02"),
    "fig13": Figure("fig13"),
    "fig14": Figure("fig14", plain=True),
    "fig15": Figure("fig15", report_ms={"inverse": 930.0, "moller-trumbore": 360.0}),
}

METHODS = ("inverse", "moller-trumbore")


@dataclass
class Row:
    figure: str
    kernel: str
    method: str
    label: str = ""
    patch: Callable[[], contextlib.AbstractContextManager] | None = None
    compile_s: float = float("nan")
    samples: list = field(default_factory=list)
    cpu: list = field(default_factory=list)  # process CPU seconds per frame, one value per round
    rays: int = 0
    max_err: float = float("nan")
    edge_px: int = -1
    image: np.ndarray | None = None

    @property
    def ms(self) -> float:
        return float(np.median(self.samples)) * 1e3

    @property
    def cpu_ms(self) -> float:
        return float(np.median(self.cpu)) * 1e3

    def best_ms(self, rounds: int) -> float:
        per_round = np.array_split(np.asarray(self.samples), rounds)
        return min(float(np.median(r)) for r in per_round if len(r)) * 1e3


# --------------------------------------------------------------------------
# Timing
# --------------------------------------------------------------------------


def _compile(row: Row, preset, size: int):
    """Compile ``row``'s frame; returns the compiled callable and its arguments."""
    settings = preset.settings.replace(kernel=row.kernel, method=row.method)
    # A fresh function object per row: jax.jit caches traces by function, and
    # an ablation row must be traced again under its patch.
    fn = jax.jit(lambda scene, camera: render_image(scene, camera, settings))
    with row.patch() if row.patch else contextlib.nullcontext():
        start = time.perf_counter()
        compiled = fn.lower(preset.scene, preset.camera).compile()
        row.compile_s = time.perf_counter() - start
    row.rays = size * size * (2 if settings.shading == "direct" and settings.shadows else 1)
    return compiled, (preset.scene, preset.camera)


def time_rows(rows: list[Row], size: int, rounds: int, repeats: int, plain_repeats: int) -> None:
    """Compile every row, then time them in turns (see the module docstring)."""
    runs = []
    for row in rows:
        preset = jaxrt.get_preset(FIGURES[row.figure].preset if row.figure in FIGURES else row.figure, size, size)
        compiled, args = _compile(row, preset, size)
        row.image = np.asarray(compiled(*args))
        runs.append((row, compiled, args))
        print(f"  compiled {row.figure} {row.label or row.kernel} {row.method}: {row.compile_s:.2f} s", flush=True)
    for _ in range(rounds):
        for row, compiled, args in runs:
            n = plain_repeats if row.kernel == "plain" else repeats
            compiled(*args).block_until_ready()  # warm-up: caches, page mappings
            cpu_start = time.process_time()
            for _ in range(n):
                start = time.perf_counter()
                compiled(*args).block_until_ready()
                row.samples.append(time.perf_counter() - start)
            row.cpu.append((time.process_time() - cpu_start) / n)


def reference_images(figures: list[str], size: int) -> dict:
    """The plain kernel's image per (figure, method): what every error is measured against."""
    out = {}
    for name in figures:
        preset = jaxrt.get_preset(FIGURES[name].preset, size, size)
        for method in METHODS:
            settings = preset.settings.replace(kernel="plain", method=method)
            out[name, method] = np.asarray(jaxrt.render(preset.scene, preset.camera, settings))
    return out


def _errors(rows: list[Row], refs: dict) -> None:
    for row in rows:
        ref = refs.get((row.figure, row.method))
        if ref is None or row.image is None:
            continue
        diff = np.abs(row.image - ref).max(axis=-1)
        row.max_err = float(diff.max())
        row.edge_px = int((diff > 1e-3).sum())


# --------------------------------------------------------------------------
# Peak memory, in a fresh process per size
# --------------------------------------------------------------------------


def _memory_child(size: int, chunk: int | None) -> None:
    """Render fig. 14 at ``size`` and print the VmHWM before and after (kB)."""

    def hwm() -> int:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("VmHWM"))

    small = jaxrt.get_preset("fig14", 16, 16)
    settings = small.settings.replace(kernel="fast", **({"chunk_size": chunk} if chunk else {}))
    jaxrt.render(small.scene, small.camera, settings).block_until_ready()
    before = hwm()
    p = jaxrt.get_preset("fig14", size, size)
    image = jaxrt.render(p.scene, p.camera, settings)
    image.block_until_ready()
    print(f"{before} {hwm()} {image.nbytes // 1024}")


def measure_memory(sizes: list[int], chunk: int | None) -> list[tuple[int, int, int, int]]:
    """``(size, baseline kB, peak kB, image kB)`` per size, each from a fresh process."""
    out = []
    for size in sizes:
        cmd = [sys.executable, __file__, "--_memory-child", str(size)] + (["--chunk", str(chunk)] if chunk else [])
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        before, peak, image = map(int, res.stdout.split()[-3:])
        out.append((size, before, peak, image))
    return out


# --------------------------------------------------------------------------
# Ablation: the final frame with one trick taken out at a time
# --------------------------------------------------------------------------


@contextlib.contextmanager
def _patched(module, **attrs) -> Iterator[None]:
    old = {k: getattr(module, k) for k in attrs}
    for k, v in attrs.items():
        setattr(module, k, v)
    try:
        yield
    finally:
        for k, v in old.items():
            setattr(module, k, v)


def _shadow_variant(from_light: bool):
    """shading._direct_light with the shadow ray as a unit direction and a distance,
    traced from the surface (one origin per ray, as it first was) or from the light."""
    import jax.numpy as jnp

    def direct_light(scene, srf, intersector):
        to_light = scene.light.position - srf.point
        r2 = shading._dot(to_light, to_light)
        cos = jnp.maximum(shading._dot(to_light * jax.lax.rsqrt(r2)[:, None], srf.normal), 0.0)
        D = scene.light.power * (cos / (4 * jnp.pi * r2))[:, None]
        if intersector is None:
            return D
        with jax.named_scope("shadow_rays"):
            origin = shading.spawn(srf.point, srf.normal, srf.t, extent=srf.extent)
            to_light = scene.light.position - origin
            dist = jnp.sqrt(shading._dot(to_light, to_light))
            toward = to_light / dist[:, None]
            if from_light:
                blocked = intersector.occluded(scene, scene.light.position, -toward, dist)
            else:
                blocked = intersector.occluded(scene, origin, toward, dist)
            return jnp.where(blocked[:, None], 0.0, D)

    return direct_light


_forward_shadow_direct_light = _shadow_variant(from_light=False)
_unit_shadow_direct_light = _shadow_variant(from_light=True)


def _camera_rays_as_plain(pixel, width):
    return (pixel % width).astype(np.float32) + 0.5, (pixel // width).astype(np.float32) + 0.5


def _with_kernel(**options):
    """Patch the fast kernel's tuning knobs (the name render.py calls at trace time)."""

    def make(kernel, method):
        return accel.make(method, **options) if kernel == "fast" else _orig_make_intersector(kernel, method)

    return lambda: _patched(_render_module, make_intersector=make)


_orig_make_intersector = _render_module.make_intersector

#: label -> patch; each row is the final frame with one change.
ABLATIONS: dict[str, Callable | None] = {
    "final": None,
    "shadow rays from the surface": lambda: _patched(shading, _direct_light=_forward_shadow_direct_light),
    "shadow rays from the light, unit direction + distance": lambda: _patched(
        shading, _direct_light=_unit_shadow_direct_light
    ),
    "camera.primary_rays + int div": lambda: _patched(
        accel, primary_rays=jaxrt.camera.primary_rays, pixel_centres=_camera_rays_as_plain
    ),
    "vec.dot / max_abs reductions in shading": lambda: _patched(shading, _dot=vec.dot, _max_abs=vec.max_abs),
    "t and id carried separately": _with_kernel(pack=False),
    "1 triangle per loop step": _with_kernel(group=1),
    "all triangles in one step (one-trip loop)": lambda: _patched(accel, _groups=lambda count, group: (count, 1)),
}

#: Kernel knobs for --sweep.
SWEEP = {f"group={g}": _with_kernel(group=g) for g in (1, 2, 4, 6, 8, 10, 15)}


# --------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------


def machine() -> str:
    model = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    flags = "avx512f" if "avx512f" in open("/proc/cpuinfo").read() else "no avx512"
    return (
        f"{model}, {cores} cores ({flags}); Python {platform.python_version()}, jax {jax.__version__}, "
        f"jaxlib {importlib.import_module('jaxlib').__version__}; XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}; "
        f"load average {os.getloadavg()[0]:.2f}"
    )


def print_table(rows: list[Row], rounds: int, size: int) -> None:
    print(f"\n| figure | kernel | method | compile s | ms/frame (median) | best round ms | CPU ms/frame | "
          f"Mrays/s | max err vs plain | pixels > 1e-3 | report ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        fig = FIGURES.get(row.figure)
        report = fig.report_ms.get(row.method) if fig else None
        report_txt = f"{report:.0f} (at 500x500)" if report else "-"
        if row.kernel == "plain" and row.patch is None:
            err = "reference"
            frac = "-"
        else:
            err = f"{row.max_err:.2g}"
            frac = f"{row.edge_px} ({100 * row.edge_px / size**2:.3f} %)"
        print(
            f"| {row.figure} | {row.label or row.kernel} | {row.method} | {row.compile_s:.2f} | {row.ms:.2f} | "
            f"{row.best_ms(rounds):.2f} | {row.cpu_ms:.2f} | {row.rays / row.ms / 1e3:.1f} | {err} | {frac} | "
            f"{report_txt} |"
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=500, help="image width = height (default 500)")
    parser.add_argument("--rounds", type=int, default=5, help="rounds of turns (default 5)")
    parser.add_argument("--repeats", type=int, default=10, help="back-to-back frames per row per round (default 10)")
    parser.add_argument("--plain-repeats", type=int, default=1, help="the same for the plain kernel (default 1)")
    parser.add_argument("--figures", default=",".join(FIGURES), help=f"comma-separated (default {','.join(FIGURES)})")
    parser.add_argument("--no-plain", action="store_true", help="skip timing the plain kernel")
    parser.add_argument("--no-memory", action="store_true", help="skip the peak-memory runs")
    parser.add_argument("--memory-sizes", default="500,2000,4000", help="sizes for peak memory (default 500,2000,4000)")
    parser.add_argument("--chunk", type=int, default=None, help="Settings.chunk_size for the memory runs")
    parser.add_argument("--ablation", action="store_true", help="fig. 14: the final frame with one trick removed per row")
    parser.add_argument("--sweep", action="store_true", help="fig. 14: fast kernel group sizes")
    parser.add_argument("--_memory-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args._memory_child:
        _memory_child(args._memory_child, args.chunk)
        return 0

    print("command: " + " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]))
    print("machine: " + machine())
    figures = [f.strip() for f in args.figures.split(",") if f.strip()]
    unknown = [f for f in figures if f not in FIGURES]
    if unknown:
        parser.error(f"--figures: unknown {', '.join(unknown)}; known: {', '.join(FIGURES)}")

    if args.ablation or args.sweep:
        table = ABLATIONS if args.ablation else SWEEP
        rows = [Row("fig14", "fast", m, label=label, patch=patch) for label, patch in table.items() for m in METHODS]
        if args.ablation and not args.no_plain:
            rows += [Row("fig14", "plain", m, label="plain kernel") for m in METHODS]
            rows += [Row("fig14", "plain", m, label="plain, shadow rays from the surface", patch=ABLATIONS[
                "shadow rays from the surface"]) for m in METHODS]
        figures = ["fig14"]
    else:
        rows = []
        for name in figures:
            rows += [Row(name, "fast", m) for m in METHODS]
            if FIGURES[name].plain and not args.no_plain:
                rows += [Row(name, "plain", m) for m in METHODS]
    print(f"\n{args.size} x {args.size}, {args.rounds} rounds x {args.repeats} frames per row "
          f"({args.plain_repeats} for the plain kernel)")
    refs = reference_images(figures, args.size)
    time_rows(rows, args.size, args.rounds, args.repeats, args.plain_repeats)
    _errors(rows, refs)
    print_table(rows, args.rounds, args.size)
    print("\nload average after: %.2f" % os.getloadavg()[0])

    if not args.no_memory and not (args.ablation or args.sweep):
        sizes = [int(s) for s in args.memory_sizes.split(",") if s.strip()]
        print("\nPeak memory, fig14, fast kernel, fresh process per size "
              f"(chunk_size {args.chunk or jaxrt.Settings().chunk_size}):\n")
        print("| size | VmHWM before (16x16 frame) MiB | VmHWM after MiB | growth MiB | output image MiB | "
              "growth - 2 images MiB |")
        print("|---|---|---|---|---|---|")
        for size, before, peak, image in measure_memory(sizes, args.chunk):
            print(f"| {size} x {size} | {before / 1024:.0f} | {peak / 1024:.0f} | {(peak - before) / 1024:.0f} | "
                  f"{image / 1024:.0f} | {(peak - before - 2 * image) / 1024:.0f} |")
        print("\n(The frame holds its output twice at its peak: lax.map's stacked chunk results and the "
              "cropped (H, W, 3) copy; what is left is the per-chunk working set.)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
