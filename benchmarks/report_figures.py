"""Time the report's figures: compile time, ms per frame, Mrays/s, error, peak memory.

    python benchmarks/report_figures.py                      # figs 2, 13, 14, 15 at 500 x 500
    python benchmarks/report_figures.py --size 256 --rounds 2 --repeats 5 --no-memory
    python benchmarks/report_figures.py --ablation           # docs/performance.md's table
    python benchmarks/report_figures.py --sweep              # kernel knobs (group size, packing)
    python benchmarks/report_figures.py --recursive          # figs 16, 17, 29: mirrors, glass (issue 3)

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

``--recursive`` (report §7, §8, §10) times the presets with a bounce loop
(``RECURSIVE_FIGURES``) the same way and prints its own tables: per figure
the segments traced (camera and bounce rays, from
``jaxrt.render_pixels(..., return_stats=True)``), shadow rays, Mrays/s over all
of them, the bounce depths reached; the preset against ``min_weight=0`` and
against ``compact=0`` (the dense loop, with the share of a plain scan's
slots that are dead); ``tree`` against ``stochastic`` at about equal time
with errors against a many-slot tree reference; fig. 14's frame with 20 and
0 bounces (no loop is compiled) and the refraction equations in each
jaxpr; and fig. 29 through ``render_tiles`` on 1 and 2 host devices (the
process sets ``--xla_force_host_platform_device_count=2`` in ``XLA_FLAGS``
before JAX starts, in this mode only, or as ``--host-devices N`` says).
``--parts figures,depth0,branching,skip,devices`` adds each figure against
itself with ``max_bounces=0`` (the bounce loop's cost per segment).

To add a figure, add a row to ``FIGURES`` (or ``RECURSIVE_FIGURES``).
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


def _host_devices_flag(argv: list[str]) -> None:
    """``--recursive`` times ``render_tiles`` on 2 host devices: XLA must be told before JAX starts.

    Only that mode (or an explicit ``--host-devices N``) changes ``XLA_FLAGS``;
    the other modes run as before.
    """
    n = None
    for i, a in enumerate(argv):
        if a == "--host-devices" and i + 1 < len(argv):
            n = argv[i + 1]
        elif a.startswith("--host-devices="):
            n = a.split("=", 1)[1]
    if n is None and "--recursive" in argv:
        n = "2"
    flags = os.environ.get("XLA_FLAGS", "")
    if n is not None and int(n) > 1 and "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={int(n)}".strip()


if __name__ == "__main__":
    _host_devices_flag(sys.argv[1:])

import jaxrt  # noqa: E402  (first: it sets XLA_FLAGS before JAX starts)
import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxrt import accel, shading, vec  # noqa: E402
from jaxrt.vec import V3  # noqa: E402
from jaxrt.render import render_image  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _harness import source_state  # noqa: E402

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
    report_note: str = ""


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
    changes: dict = field(default_factory=dict)  # Settings fields changed from the preset's
    build: Callable | None = None  # (row, preset, size) -> (callable, args); default: _compile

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
    settings = preset.settings.replace(kernel=row.kernel, method=row.method, **row.changes)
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
        compiled, args = (row.build or _compile)(row, preset, size)
        row.image = np.asarray(compiled(*args))
        runs.append((row, compiled, args))
        print(f"  compiled {row.figure} {row.label or row.kernel} {row.method}: {row.compile_s:.2f} s", flush=True)
    for _ in range(rounds):
        for row, compiled, args in runs:
            n = plain_repeats if row.kernel == "plain" else repeats
            jax.block_until_ready(compiled(*args))  # warm-up: caches, page mappings
            cpu_start = time.process_time()
            for _ in range(n):
                start = time.perf_counter()
                jax.block_until_ready(compiled(*args))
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
    """``shading.point_light_factor`` with the shadow ray as a unit direction and a distance,
    traced from the surface (one origin per ray, as it first was) or from the light."""
    import jax.numpy as jnp

    def point_light_factor(scene, srf, intersector=None, viewer=None):
        light = V3.of(scene.light.position)
        to_light = light - srf.point
        r2 = vec.dot(to_light, to_light)
        cos = jnp.maximum(vec.dot(to_light * jax.lax.rsqrt(r2), srf.normal), 0.0)
        g = cos / (4 * jnp.pi * r2)
        if intersector is None:
            return g
        with jax.named_scope("shadow_rays"):
            origin = shading.spawn(srf.point, srf.normal, srf.t, extent=srf.extent)
            to_light = light - origin
            dist = jnp.sqrt(vec.dot(to_light, to_light))
            toward = to_light * (1.0 / dist)
            if from_light:  # a shared origin: the intersector may still cull with viewer
                blocked = intersector.occluded(scene, light, -toward, dist, viewer=viewer)
            else:
                blocked = intersector.occluded(scene, origin, toward, dist, viewer=viewer)
            return jnp.where(blocked, 0.0, g)

    return point_light_factor


_forward_shadow_factor = _shadow_variant(from_light=False)
_unit_shadow_factor = _shadow_variant(from_light=True)


def _pixel_centres_by_division(pixel, width):
    return (pixel % width).astype(np.float32) + 0.5, (pixel // width).astype(np.float32) + 0.5


def _with_kernel(**options):
    """Patch the fast kernel's tuning knobs (the name render.py calls at trace time)."""

    def make(kernel, method):
        return accel.BruteForce(method, **options) if kernel == "fast" else _orig_make_intersector(kernel, method)

    return lambda: _patched(_render_module, make_intersector=make)


_orig_make_intersector = _render_module.make_intersector

#: label -> patch; each row is the final frame with one change.
ABLATIONS: dict[str, Callable | None] = {
    "final": None,
    "shadow rays from the surface": lambda: _patched(shading, point_light_factor=_forward_shadow_factor),
    "shadow rays from the light, unit direction + distance": lambda: _patched(
        shading, point_light_factor=_unit_shadow_factor
    ),
    "pixel centres by integer division": lambda: _patched(
        _render_module, pixel_centres=_pixel_centres_by_division
    ),
    "t and id carried separately": _with_kernel(pack=False),
    "1 triangle per loop step": _with_kernel(group=1),
}
# Rows of earlier runs that have nothing left to switch back to: "camera.primary_rays"
# (one camera-ray code now, jaxrt.camera.camera_rays), "vec.dot / max_abs reductions
# in shading" (every vector is a jaxrt.vec.V3 of components) and "all triangles in one
# step (one-trip loop)" (the loop layout is the fast kernel's own, not a public knob).

#: Kernel knobs for --sweep.
SWEEP = {f"group={g}": _with_kernel(group=g) for g in (1, 2, 4, 6, 8, 10, 15)}


# --------------------------------------------------------------------------
# --recursive: mirrors, glass, semi-specular (report §7, §8, §10; issue 3)
# --------------------------------------------------------------------------

#: Presets with a bounce loop, and the report's times for them (its machine is
#: not known; fig. 29's 8500 ms is with jittered 16x anti-aliasing).
RECURSIVE_FIGURES: dict[str, Figure] = {
    "fig16": Figure("fig16"),
    "fig17": Figure("fig17", report_ms={"moller-trumbore": 430.0}),
    "fig17_smoked": Figure("fig17_smoked"),
    "fig29": Figure("fig29", report_note="8500 with 16x AA, 20 bounces"),
}

RECURSIVE_PARTS = ("figures", "branching", "skip", "devices")
#: Parts run only when named in --parts.
EXTRA_PARTS = ("depth0",)


def _recursive_row(name: str, label: str, **changes) -> Row:
    return Row(name, "fast", jaxrt.get_preset(name, 8, 8).settings.method, label=label, changes=changes)


def path_stats(name: str, size: int, changes: dict) -> dict:
    """Per-pixel bounce statistics of preset ``name`` with ``changes``, from
    ``jaxrt.render_pixels(..., return_stats=True)`` over the frame's chunks (the
    same chunks and seed as ``render``), plus what the dense loop would trace.

    * ``segments``: ray segments traced (camera ray + every bounce ray, every
      sample) per frame; ``shadow``: shadow rays, one per segment (the local
      colour is computed for every ray of a batch, a miss or a mirror hit too);
    * ``depth_mean`` over all pixels, ``depth_mean_deep`` over the pixels
      that bounce at least once, ``depth_max``;
    * ``dense_slots``: what a plain scan traces, per chunk of paths
      ``paths * slots * depths run`` (the chunk's deepest path) plus the
      camera rays; ``dead`` = 1 - segments / dense_slots;
    * ``image``: the colours, to check against the frame.
    """
    p = jaxrt.get_preset(name, size, size)
    s = p.settings.replace(**changes)
    seed = np.uint32(0)

    @jax.jit
    def run(scene, camera, ids):
        colour, st = jaxrt.render_pixels(scene, camera, s, ids, jax.numpy.asarray(seed), return_stats=True)
        return colour, st.depth, st.segments

    n = size * size
    chunk = min(s.chunk_size, n)
    splits = p.scene.materials.has("glass_fresnel")
    stochastic = s.branching == "stochastic" and splits
    spp = s.spp if stochastic else 1
    slots = 1 if (stochastic or not splits) else s.slots
    colours, depths, segs = [], [], []
    dense = 0
    for start in range(0, n, chunk):
        ids = np.minimum(np.arange(start, start + chunk, dtype=np.int32), n - 1)
        c, dp, sg = (np.asarray(a)[: min(chunk, n - start)] for a in run(p.scene, p.camera, ids))
        colours.append(c), depths.append(dp), segs.append(sg)
        dense += len(dp) * spp * (1 + slots * int(dp.max()))
    depth = np.concatenate(depths)
    segments = int(np.concatenate(segs).astype(np.int64).sum())
    deep = depth > 0
    return {
        "segments": segments,
        "shadow": segments if s.shading == "direct" and s.shadows else 0,
        "depth_mean": float(depth.mean()),
        "depth_mean_deep": float(depth[deep].mean()) if deep.any() else 0.0,
        "deep_share": float(deep.mean()),
        "depth_max": int(depth.max()),
        "dense_slots": dense,
        "dead": 1.0 - segments / dense,
        "image": np.concatenate(colours).reshape(size, size, 3),
    }


def _errors_against(image: np.ndarray, ref: np.ndarray) -> tuple[float, float, float]:
    """``(MAE, RMSE, max)`` over pixels and channels, linear RGB."""
    diff = np.abs(image.astype(np.float64) - ref)
    return float(diff.mean()), float(np.sqrt((diff**2).mean())), float(diff.max())


def _tiles_build(n_devices: int):
    """A Row.build: ``jaxrt.render_tiles`` on the first ``n_devices`` devices (the
    CLI's ``--devices`` path); compile s is the first call, compiles included."""

    def build(row: Row, preset, size: int):
        devices = jax.devices()[:n_devices]
        settings = preset.settings.replace(**row.changes)

        def call():
            return jaxrt.render_tiles(preset.scene, preset.camera, settings, progress=False, devices=devices)

        start = time.perf_counter()
        call()
        row.compile_s = time.perf_counter() - start
        return call, ()

    return build


def _count_eqns(fn, *args, where) -> int:
    """Equations of ``fn``'s jaxpr (all sub-jaxprs included) for which ``where(eqn)`` holds."""
    def walk(jaxpr):
        n = 0
        for e in jaxpr.eqns:
            n += bool(where(e))
            for p in e.params.values():
                for sub in p if isinstance(p, (tuple, list)) else (p,):
                    inner = getattr(sub, "jaxpr", sub)
                    if hasattr(inner, "eqns"):
                        n += walk(inner)
        return n

    return walk(jax.make_jaxpr(fn)(*args).jaxpr)


def _in_scope(scope: str):
    """``where`` for :func:`_count_eqns`: the equation's ``jax.named_scope`` path names ``scope``."""
    return lambda e: scope in str(e.source_info.name_stack).replace("(", "/").replace(")", "/").split("/")


def recursive(args) -> None:
    """The ``--recursive`` tables (see ``docs/benchmarks.md``, "Mirrors and glass")."""
    size, rounds, repeats = args.size, args.rounds, args.repeats
    names = [f.strip() for f in (args.figures or ",".join(RECURSIVE_FIGURES)).split(",") if f.strip()]
    unknown = [f for f in names if f not in RECURSIVE_FIGURES]
    if unknown:
        raise SystemExit(f"--figures: unknown {', '.join(unknown)}; known with --recursive: {', '.join(RECURSIVE_FIGURES)}")
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    print(f"\n{size} x {size}, {rounds} rounds x {repeats} frames per row, rows of a table taking turns; "
          f"{len(jax.devices())} host device(s)")

    if "figures" in parts:
        rows = []
        for name in names:
            rows.append(_recursive_row(name, "preset"))
            rows.append(_recursive_row(name, "min_weight=0", min_weight=0.0))
            rows.append(_recursive_row(name, "compact=0 (dense)", compact=0))
        if "fig29" in names and not args.no_aa:
            rows.append(_recursive_row("fig29", "jittered:16 AA of edge pixels", aa="jittered:16"))
        time_rows(rows, size, rounds, repeats, repeats)
        stats = {}
        for row in rows:
            if not row.changes.get("aa"):
                stats[row.figure, row.label] = path_stats(row.figure, size, row.changes)
        by = {(r.figure, r.label): r for r in rows}

        print(f"\n### Recursive figures ({size} x {size}, preset settings)\n")
        print("| figure | max bounces | compile s | ms/frame (median) | best round ms | CPU ms/frame | "
              "segments/frame | of which bounces | shadow rays | Mrays/s (all rays) | mean depth (all px) | "
              "mean depth (px that bounce) | px that bounce | max depth | frame = stats image | report ms |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for name in names:
            row, st = by[name, "preset"], stats[name, "preset"]
            fig = RECURSIVE_FIGURES[name]
            report = fig.report_ms.get(row.method)
            report_txt = f"{report:.0f}" if report else (fig.report_note or "-")
            same = np.array_equal(row.image, st["image"])
            rays = st["segments"] + st["shadow"]
            mb = jaxrt.get_preset(name, 8, 8).settings.max_bounces
            print(f"| {name} | {mb} | {row.compile_s:.2f} | {row.ms:.1f} | {row.best_ms(rounds):.1f} | {row.cpu_ms:.1f} | "
                  f"{st['segments']:,} | {st['segments'] - size * size:,} | {st['shadow']:,} | "
                  f"{rays / row.ms / 1e3:.1f} | {st['depth_mean']:.3f} | {st['depth_mean_deep']:.2f} | "
                  f"{100 * st['deep_share']:.1f} % | {st['depth_max']} | {'yes' if same else 'NO'} | {report_txt} |")
        if ("fig29", "jittered:16 AA of edge pixels") in by:
            row = by["fig29", "jittered:16 AA of edge pixels"]
            print(f"\nfig29 with jittered 16x anti-aliasing of edge pixels (the report's 8500 ms configuration): "
                  f"compile {row.compile_s:.2f} s, {row.ms:.1f} ms/frame (median), best round {row.best_ms(rounds):.1f}, "
                  f"CPU {row.cpu_ms:.1f} ms/frame")

        print("\n### min_weight cut-off (preset 1e-4 against 0)\n")
        print("| figure | ms (1e-4) | ms (0) | CPU ms (1e-4) | CPU ms (0) | time 0 / 1e-4 | segments (1e-4) | "
              "segments (0) | max depth (1e-4) | max depth (0) | max px diff | MAE diff |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for name in names:
            a, b = by[name, "preset"], by[name, "min_weight=0"]
            sa, sb = stats[name, "preset"], stats[name, "min_weight=0"]
            diff = np.abs(a.image.astype(np.float64) - b.image)
            print(f"| {name} | {a.ms:.1f} | {b.ms:.1f} | {a.cpu_ms:.1f} | {b.cpu_ms:.1f} | {b.cpu_ms / a.cpu_ms:.2f} | "
                  f"{sa['segments']:,} | {sb['segments']:,} | {sa['depth_max']} | {sb['depth_max']} | "
                  f"{diff.max():.2g} | {diff.mean():.2g} |")

        print(f"\n### Dead rays: the wavefront (compact={jaxrt.Settings().compact}, preset) against "
              "compact=0 (dense loop)\n")
        print("| figure | slots | live segments | plain-scan slots (paths x slots x depths run + camera) | "
              "dead share | ms wavefront | ms dense | CPU ms wavefront | CPU ms dense | dense / wavefront (CPU) | "
              "images equal |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for name in names:
            a, b = by[name, "preset"], by[name, "compact=0 (dense)"]
            st = stats[name, "preset"]
            p = jaxrt.get_preset(name, 8, 8)
            k = p.settings.slots if p.scene.materials.has("glass_fresnel") else 1
            eq = "bit-identical" if np.array_equal(a.image, b.image) else \
                f"max diff {np.abs(a.image - b.image).max():.2g}"
            print(f"| {name} | {k} | {st['segments']:,} | {st['dense_slots']:,} | {100 * st['dead']:.1f} % | "
                  f"{a.ms:.1f} | {b.ms:.1f} | {a.cpu_ms:.1f} | {b.cpu_ms:.1f} | {b.cpu_ms / a.cpu_ms:.2f} | {eq} |")
        if ("fig29", "preset") in by:
            # Determinism: the wavefront's image does not depend on its batching or the chunks.
            base = by["fig29", "preset"]
            p = jaxrt.get_preset("fig29", size, size)
            for change in ({"compact": 4096}, {"chunk_size": 30000}):
                other = np.asarray(jaxrt.render(p.scene, p.camera, p.settings.replace(**change)))
                same = np.array_equal(other, base.image)
                print(f"\nfig29 with {change} against the preset's frame: "
                      f"{'bit-identical' if same else f'DIFFERS (max {np.abs(other - base.image).max():.2g})'}")
        del rows, by, stats

    if "depth0" in parts:
        _depth0(args, [n for n in names if n != "fig16"])
    print(f"\n(load average {os.getloadavg()[0]:.2f})")
    if "branching" in parts:
        _branching(args, [n for n in ("fig29", "fig17") if n in names])

    if "skip" in parts:
        rows = [Row("fig14", "fast", "moller-trumbore", label=f"max_bounces={m}", changes={"max_bounces": m})
                for m in (20, 0)]
        time_rows(rows, size, rounds, repeats, repeats)
        a, b = rows
        print("\n### What is not needed is not compiled\n")
        print("| scene | variant | compile s | ms/frame (median) | CPU ms/frame | evidence in the jaxpr |")
        print("|---|---|---|---|---|---|")
        p = jaxrt.get_preset("fig14", 8, 8)
        jaxprs = [str(jax.make_jaxpr(lambda sc, c, s=p.settings.replace(max_bounces=m): render_image(sc, c, s))(
            p.scene, p.camera)) for m in (20, 0)]
        same = "identical jaxprs for 20 and 0" if jaxprs[0] == jaxprs[1] else "jaxprs DIFFER"
        for row in rows:
            print(f"| fig14 (diffuse only) | {row.label} | {row.compile_s:.2f} | {row.ms:.1f} | {row.cpu_ms:.1f} | "
                  f"{same}; images equal: {np.array_equal(a.image, b.image)} |")
        for name in ("fig16", "fig17", "fig29"):
            p = jaxrt.get_preset(name, 8, 8)
            fn = lambda sc, c, s=p.settings: render_image(sc, c, s)  # noqa: E731
            refr = _count_eqns(fn, p.scene, p.camera, where=_in_scope("refraction"))
            loops = _count_eqns(fn, p.scene, p.camera, where=lambda e: e.primitive.name == "while")
            kinds = sorted({k for k in ("mirror", "glass", "glass_fresnel", "semi_specular") if p.scene.materials.has(k)})
            print(f"| {name} ({', '.join(kinds)}) | preset | - | - | - | {refr} equations in 'refraction' scopes, "
                  f"{loops} while loops |")
        print(f"\nfig14: max_bounces=20 / max_bounces=0: {a.ms / b.ms:.3f} (median), {a.cpu_ms / b.cpu_ms:.3f} (CPU)")

    if "devices" in parts:
        print(f"\n(load average {os.getloadavg()[0]:.2f})")
        n_dev = len(jax.devices())
        counts = [n for n in (1, 2) if n <= n_dev]
        if n_dev < 2:
            print("\n(only one host device: run with --host-devices 2 for the 2-device row)")
        rows = [_recursive_row("fig29", "render()")]
        rows += [Row("fig29", "fast", rows[0].method, label=f"render_tiles, {n} device{'s' * (n > 1)}",
                     build=_tiles_build(n)) for n in counts]
        time_rows(rows, size, rounds, repeats, repeats)
        print("\n### fig29 on host devices (render_tiles work queue, one thread per device)\n")
        print("| call | compile s (first call) | ms/frame (median) | best round ms | CPU ms/frame | "
              "speed-up over render() (median) | image = render()'s |")
        print("|---|---|---|---|---|---|---|")
        for row in rows:
            same = np.array_equal(row.image, rows[0].image)
            print(f"| {row.label} | {row.compile_s:.2f} | {row.ms:.1f} | {row.best_ms(rounds):.1f} | {row.cpu_ms:.1f} | "
                  f"{rows[0].ms / row.ms:.2f} | {'bit-identical' if same else 'DIFFERS'} |")


def _depth0(args, names: list[str]) -> None:
    """Where the time goes: each figure against itself with ``max_bounces=0`` (camera
    and shadow rays only), so the bounce loop's cost per segment is the difference
    over the bounce segments."""
    size, rounds, repeats = args.size, args.rounds, args.repeats
    rows = []
    for name in names:
        rows += [_recursive_row(name, "preset"), _recursive_row(name, "max_bounces=0", max_bounces=0)]
    time_rows(rows, size, rounds, repeats, repeats)
    n = size * size
    print(f"\n### Depth 0 against the bounces ({size} x {size})\n")
    print("| figure | ms (preset) | ms (max_bounces=0) | CPU ms (preset) | CPU ms (max_bounces=0) | bounce segments | "
          "CPU us per camera ray (depth 0) | CPU us per bounce segment | bounce segment / camera ray (CPU) | "
          "same, wall ms |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        full, zero = (r for r in rows if r.figure == name)
        bounces = path_stats(name, size, {})["segments"] - n
        per_cam = zero.cpu_ms * 1e3 / n
        per_bounce = (full.cpu_ms - zero.cpu_ms) * 1e3 / bounces
        print(f"| {name} | {full.ms:.1f} | {zero.ms:.1f} | {full.cpu_ms:.1f} | {zero.cpu_ms:.1f} | {bounces:,} | "
              f"{per_cam:.3f} | {per_bounce:.3f} | {per_bounce / per_cam:.2f} | "
              f"{(full.ms - zero.ms) / bounces / (zero.ms / n):.2f} |")


def _branching(args, names: list[str]) -> None:
    """Tree against stochastic at about equal time, errors against a tree reference."""
    size, rounds, repeats = args.size, args.rounds, args.repeats
    spps = [int(s) for s in args.spp.split(",") if s.strip()]
    print(f"\n### tree against stochastic ({size} x {size})\n")
    for name in names:
        p = jaxrt.get_preset(name, size, size)
        if not p.scene.materials.has("glass_fresnel"):
            # Without eq. 12's split a ray has one child: both modes are one program.
            s = p.settings
            a = np.asarray(jaxrt.render(p.scene, p.camera, s))
            b = np.asarray(jaxrt.render(p.scene, p.camera, s.replace(branching="stochastic", spp=4)))
            print(f"{name} has no glass_fresnel (no ray splits): branching=stochastic, spp=4 gives "
                  f"{'the bit-identical image' if np.array_equal(a, b) else 'a DIFFERENT image'} "
                  "(spp is used only where rays split).\n")
            continue
        ref_slots, check_slots = args.ref_slots, 2 * args.ref_slots
        t0 = time.perf_counter()
        ref = np.asarray(jaxrt.render(p.scene, p.camera, p.settings.replace(slots=ref_slots)), np.float64)
        t_ref = time.perf_counter() - t0
        check = np.asarray(jaxrt.render(p.scene, p.camera, p.settings.replace(slots=check_slots)), np.float64)
        conv = _errors_against(check, ref)
        st_ref = path_stats(name, size, {"slots": ref_slots})
        print(f"{name} reference: tree, slots={ref_slots}, min_weight={p.settings.min_weight:g} "
              f"({t_ref:.1f} s with compile; {st_ref['segments']:,} segments). Against slots={check_slots}: "
              f"MAE {conv[0]:.2g}, RMSE {conv[1]:.2g}, max {conv[2]:.2g}.\n")
        rows = [_recursive_row(name, f"tree, slots={p.settings.slots}")]
        rows += [_recursive_row(name, f"stochastic, spp={n}", branching="stochastic", spp=n) for n in spps]
        time_rows(rows, size, rounds, repeats, repeats)
        tree_ms = rows[0].cpu_ms
        equal = min(rows[1:], key=lambda r: abs(np.log(r.cpu_ms / tree_ms)))
        print("| mode | compile s | ms/frame (median) | CPU ms/frame | time / tree's (CPU) | segments/frame | "
              "MAE | RMSE | max err | equal time |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for row in rows:
            err = _errors_against(row.image, ref)
            st = path_stats(name, size, row.changes)
            print(f"| {row.label} | {row.compile_s:.2f} | {row.ms:.1f} | {row.cpu_ms:.1f} | {row.cpu_ms / tree_ms:.2f} | "
                  f"{st['segments']:,} | {err[0]:.2g} | {err[1]:.2g} | {err[2]:.2g} | "
                  f"{'<- tree' if row is rows[0] else ('<- equal time' if row is equal else '')} |")
        print()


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
    parser.add_argument("--rounds", type=int, default=None, help="rounds of turns (default 5; 3 with --recursive)")
    parser.add_argument("--repeats", type=int, default=None,
                        help="back-to-back frames per row per round (default 10; 5 with --recursive)")
    parser.add_argument("--plain-repeats", type=int, default=1, help="the same for the plain kernel (default 1)")
    parser.add_argument("--figures", default=None, help=f"comma-separated (default {','.join(FIGURES)}; "
                        f"with --recursive {','.join(RECURSIVE_FIGURES)})")
    parser.add_argument("--no-plain", action="store_true", help="skip timing the plain kernel")
    parser.add_argument("--no-memory", action="store_true", help="skip the peak-memory runs")
    parser.add_argument("--memory-sizes", default="500,2000,4000", help="sizes for peak memory (default 500,2000,4000)")
    parser.add_argument("--chunk", type=int, default=None, help="Settings.chunk_size for the memory runs")
    parser.add_argument("--ablation", action="store_true", help="fig. 14: the final frame with one trick removed per row")
    parser.add_argument("--sweep", action="store_true", help="fig. 14: fast kernel group sizes")
    parser.add_argument("--recursive", action="store_true",
                        help="mirrors, glass, semi-specular (figs 16, 17, 29): bounce statistics, min_weight, dead "
                             "rays, tree against stochastic, skipped code, render_tiles on 1 and 2 host devices")
    parser.add_argument("--parts", default=",".join(RECURSIVE_PARTS),
                        help=f"--recursive: which tables (default {','.join(RECURSIVE_PARTS)}; also "
                             f"{','.join(EXTRA_PARTS)}: each figure against max_bounces=0)")
    parser.add_argument("--spp", default="1,2,3,4",
                        help="--recursive: stochastic spp to time against tree (default 1,2,3,4)")
    parser.add_argument("--ref-slots", type=int, default=64,
                        help="--recursive: tree slots of the reference image (checked against twice as many; default 64)")
    parser.add_argument("--no-aa", action="store_true", help="--recursive: skip the fig29 row with 16x anti-aliasing")
    parser.add_argument("--host-devices", type=int, default=None,
                        help="XLA host devices (set before JAX starts; default 2 with --recursive, else JAX's default)")
    parser.add_argument("--_memory-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.rounds is None:
        args.rounds = 3 if args.recursive else 5
    if args.repeats is None:
        args.repeats = 5 if args.recursive else 10

    if args._memory_child:
        _memory_child(args._memory_child, args.chunk)
        return 0

    print("command: " + " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]))
    print("machine: " + machine())
    if args.recursive:
        print("source: " + source_state())
        recursive(args)
        print("\nload average after: %.2f" % os.getloadavg()[0])
        return 0
    figures = [f.strip() for f in (args.figures or ",".join(FIGURES)).split(",") if f.strip()]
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
