"""Anti-aliasing (report §9): run time against error of every scheme and sample count.

    python benchmarks/antialiasing.py                        # 500 x 500, 1024-sample reference
    python benchmarks/antialiasing.py --size 128 --reference-samples 64 --repeats 2 --no-plot
    python benchmarks/antialiasing.py --write docs/antialiasing.png

Two views of the fig. 17 scene (glass short block, mirror tall block and
wall sphere): ``whole`` is figs. 27-28 (the default camera), ``mirror`` the
zoomed-in view of figs. 22-25. For each view and scheme (none, uniform,
jittered 2/4/8/16/64, adaptive 1/2/3, and jittered 16 on every pixel):

* the frame function (frame + edge mask + supersampling, one jit) is
  compiled once, timed apart (the persistent cache is off);
* **ms**: median of back-to-back calls after a warm-up, all rows of a view
  taking turns (the machine is shared: rows of one run compare, absolute
  numbers drift with its load; the load average is printed);
* **edge px** pixels the mask selected and **rays/px** new rays per selected
  pixel (adaptive: the mean it reached);
* ``none``, ``jittered:16`` and ``adaptive:2`` once more through
  ``render_tiles`` on two host devices (the work queue of
  ``jaxrt render --devices 2``; the image is checked to be the same);
* errors against a reference of 1024 jittered rays in **every** pixel
  (``jittered:1024:all``, with another seed): RMSE and maximum of the linear values over the
  frame, the RMSE over the selected pixels of jittered 16 (where the
  schemes differ), and PSNR and SSIM (scikit-image, ``data_range=1``) of
  the displayed values (clipped to ``[0, 1]``).

Beside them the report's times: fig. 27 without anti-aliasing in 430 ms,
fig. 28 with jittered 16 in 1450 ms (its machine is not known). The
reference takes minutes at 500 x 500; it is kept in
``~/.cache/jaxrt/benchmarks`` under a hash of jaxrt's sources, so a rerun
with unchanged code reuses it (``--fresh-reference`` recomputes).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import os
import pathlib
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("JAXRT_CACHE_DIR", "off")  # compile times must be real compiles
# Two host devices for the "on 2 devices" rows (render_tiles' work queue, what
# `jaxrt render --devices 2` runs); every other row uses the first device only.
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()

import jaxrt  # noqa: E402  (sets XLA flags before JAX starts)
import jax  # noqa: E402
import numpy as np  # noqa: E402
from _harness import compile_time, header, median_ms, source_state, time_in_turns  # noqa: E402

from jaxrt import antialias  # noqa: E402
from jaxrt.render import render_antialiased  # noqa: E402

VIEWS = {"whole": "fig27", "mirror": "fig22"}
SCHEMES = ("none", "uniform", "jittered:2", "jittered:4", "jittered:8", "jittered:16", "jittered:64",
           "adaptive:1", "adaptive:2", "adaptive:3", "jittered:16:all")
#: The report's times (ms, 500 x 500): fig. 27 without AA, fig. 28 with jittered 16.
REPORT_MS = {("whole", "none"): 430, ("whole", "jittered:16"): 1450, ("whole", "jittered:16 on 2 devices"): 1450}
#: Also timed through render_tiles on two host devices (compile s there: the first call, both devices).
TWO_DEVICE_SCHEMES = ("none", "jittered:16", "adaptive:2")
TARGET_MS = 120  # fig. 28 on this machine
#: The reference's seed differs from the rows' (0), so no row shares its random positions.
REFERENCE_SEED = 12345


def frame_function(settings, seed=0):
    """The whole frame (render + mask + supersample) for ``settings``, jitted: ``(image, Stats)``."""
    return jax.jit(lambda scene, camera: render_antialiased(scene, camera, settings, seed, return_stats=True))


def source_hash() -> str:
    root = pathlib.Path(jaxrt.__file__).parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def reference(preset, samples: int, fresh: bool) -> np.ndarray:
    folder = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache") / "jaxrt" / "benchmarks"
    w, h = preset.camera.width, preset.camera.height
    path = folder / f"aa-reference-{preset.name}-{w}x{h}-{samples}-{source_hash()}.npy"
    if path.exists() and not fresh:
        print(f"reference {preset.name}: jittered:{samples}:all loaded from {path}")
        return np.load(path)
    print(f"reference {preset.name}: jittered:{samples}:all on every pixel ...", end=" ", flush=True)
    start = time.perf_counter()
    settings = preset.settings.replace(aa=f"jittered:{samples}:all")
    image = np.asarray(frame_function(settings, REFERENCE_SEED)(preset.scene, preset.camera)[0])
    print(f"{time.perf_counter() - start:.0f} s")
    folder.mkdir(parents=True, exist_ok=True)
    np.save(path, image)
    return image


def errors(image, ref, mask) -> dict:
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    diff = image - ref
    shown, shown_ref = np.clip(image, 0, 1), np.clip(ref, 0, 1)
    return {
        "rmse": float(np.sqrt(np.mean(diff**2))),
        "max": float(np.abs(diff).max()),
        "rmse_edges": float(np.sqrt(np.mean(diff[mask] ** 2))),
        "psnr": float(peak_signal_noise_ratio(shown_ref, shown, data_range=1.0)),
        "ssim": float(structural_similarity(shown_ref, shown, data_range=1.0, channel_axis=-1)),
    }


def bench_view(view: str, size: int, schemes, kernel: str, repeats: int, rounds: int, ref_samples: int, fresh: bool):
    preset = jaxrt.get_preset(VIEWS[view], size, size)
    preset = dataclasses.replace(preset, settings=preset.settings.replace(kernel=kernel, aa="none"))
    ref = reference(preset, ref_samples, fresh)
    rows, calls = [], {}
    for text in schemes:
        fn = frame_function(preset.settings.replace(aa=text))
        seconds, compiled = compile_time(fn, preset.scene, preset.camera)
        image, stats = compiled(preset.scene, preset.camera)
        rows.append(dict(scheme=text, compile=seconds, image=np.asarray(image), pixels=int(stats.pixels),
                         rays=int(stats.rays)))
        calls[text] = lambda compiled=compiled: jax.block_until_ready(compiled(preset.scene, preset.camera))
    # The CLI's path on two devices: frame tiles, then edge-pixel batches, from a
    # shared queue (bit-identical to the one-device frame, so the same errors).
    devices = jax.devices()[:2]
    for text in [t for t in TWO_DEVICE_SCHEMES if t in schemes] if len(devices) == 2 else []:
        settings = preset.settings.replace(aa=text)
        name = f"{text} on 2 devices"
        start = time.perf_counter()
        image = jaxrt.render_tiles(preset.scene, preset.camera, settings, progress=False, devices=devices)
        first = time.perf_counter() - start
        same = next(r for r in rows if r["scheme"] == text)
        assert np.array_equal(image, same["image"]), "render_tiles on 2 devices differs from the frame"
        rows.append(dict(same, scheme=name, compile=first))
        calls[name] = lambda settings=settings: jaxrt.render_tiles(
            preset.scene, preset.camera, settings, progress=False, devices=devices)
    # What every edge-only scheme supersamples: the mask of the plain frame.
    plain = np.asarray(jaxrt.render(preset.scene, preset.camera, preset.settings))
    mask = np.asarray(antialias.edge_mask(plain))
    # One piece of the pass on its own, for "what dominates": the mask and the list of its pixels.
    n = size * size
    mask_fn = jax.jit(lambda img: antialias.compact(antialias.edge_mask(img).reshape(-1), n))
    calls["(mask + list)"] = lambda: mask_fn(plain).block_until_ready()
    samples = time_in_turns(calls, repeats=repeats, rounds=rounds)
    for r in rows:
        r["ms"] = median_ms(samples[r["scheme"]])
        r.update(errors(r["image"], ref, mask))
    return rows, median_ms(samples["(mask + list)"]), mask.mean()


def table(view, rows, mask_ms, edge_share, kernel) -> None:
    print(f"\n## {view} ({VIEWS[view]} view), kernel={kernel}: edge mask {edge_share:.1%} of the frame, "
          f"mask + pixel list {mask_ms:.1f} ms\n")
    print("| scheme | rays/px | edge px | compile s | ms per frame | RMSE | max error | RMSE on edges | PSNR dB | SSIM | report ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        per = f"{r['rays'] / r['pixels']:.1f}" if r["pixels"] else "0"
        rep = REPORT_MS.get((view, r["scheme"]), "")
        print(f"| {r['scheme']} | {per} | {r['pixels']} | {r['compile']:.1f} | {r['ms']:.0f} | {r['rmse']:.2e} | "
              f"{r['max']:.2f} | {r['rmse_edges']:.2e} | {r['psnr']:.2f} | {r['ssim']:.4f} | {rep} |")


def plot(results, path) -> None:
    """RMSE over the frame (top) and over the edge pixels (bottom) against ms per frame, a panel per view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(results), figsize=(6.2 * len(results), 8.4), squeeze=False)
    for col, (view, rows) in enumerate(results.items()):
        for ax, key, what in ((axes[0, col], "rmse", "RMSE over the frame"),
                              (axes[1, col], "rmse_edges", "RMSE over the edge pixels")):
            for family, marker in (("none", "s"), ("uniform", "D"), ("jittered", "o"), ("adaptive", "^")):
                pts = [r for r in rows if r["scheme"].split(":")[0] == family and not r["scheme"].endswith(":all")
                       and "devices" not in r["scheme"]]
                if pts:
                    ax.plot([r["ms"] for r in pts], [r[key] for r in pts], marker=marker, label=family)
                for r in pts:
                    if ":" in r["scheme"]:
                        ax.annotate(r["scheme"].split(":")[1], (r["ms"], r[key]), textcoords="offset points",
                                    xytext=(4, 4), fontsize=8)
            for r in rows:
                if r["scheme"].endswith(":all"):
                    ax.plot([r["ms"]], [r[key]], "x", color="k", label=r["scheme"])
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("ms per frame (frame + mask + supersampling)")
            ax.set_ylabel(f"{what}\nagainst jittered:1024 on every pixel")
            ax.set_title(f"{view} ({VIEWS[view]})")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"\nplot -> {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=500)
    parser.add_argument("--views", default="whole,mirror")
    parser.add_argument("--schemes", default=",".join(SCHEMES))
    parser.add_argument("--kernel", default="fast", choices=("fast", "plain"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--reference-samples", type=int, default=1024)
    parser.add_argument("--fresh-reference", action="store_true")
    parser.add_argument("--write", default="docs/antialiasing.png", help="the plot's path")
    parser.add_argument("--no-plot", action="store_true")
    args = parser.parse_args()
    header("Anti-aliasing: time against error (report §9)")
    print(f"jaxrt: {source_state()}")
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    results = {}
    for view in args.views.split(","):
        rows, mask_ms, share = bench_view(view, args.size, args.schemes.split(","), args.kernel, args.repeats,
                                          args.rounds, args.reference_samples, args.fresh_reference)
        table(view, rows, mask_ms, share, args.kernel)
        results[view] = rows
    print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for view, rows in results.items():
        by = {r["scheme"]: r for r in rows}
        if "jittered:16" not in by:
            continue
        j = by["jittered:16"]
        if view == "whole":
            for r in (j, by.get("jittered:16 on 2 devices")):
                if r:
                    print(f"fig 28 (whole, {r['scheme']} on edges): {r['ms']:.0f} ms per frame; target {TARGET_MS} ms "
                          f"{'met' if r['ms'] <= TARGET_MS else 'missed'}; report 1450 ms")
        reach = [r for r in rows if r["scheme"].startswith("adaptive") and "devices" not in r["scheme"]
                 and r["rmse"] <= j["rmse"]]
        if reach:
            best = min(reach, key=lambda r: r["ms"])
            verdict = "in less time" if best["ms"] < j["ms"] else "but not in less time"
            print(f"{view}: {best['scheme']} reaches jittered:16's RMSE ({best['rmse']:.2e} <= {j['rmse']:.2e}) "
                  f"in {best['ms']:.0f} ms against {j['ms']:.0f} ms, {verdict}")
        else:
            print(f"{view}: no adaptive depth reaches jittered:16's RMSE")
    if not args.no_plot:
        plot(results, args.write)


if __name__ == "__main__":
    main()
