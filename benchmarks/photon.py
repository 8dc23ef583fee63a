"""Caustics: jaxrt's photon mapper against Mitsuba 3's particle tracer and jaxrt's path tracer.

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so \\
        flock /tmp/jaxrt-bench.lock python benchmarks/photon.py --plot docs/photon-benchmark.png
    python benchmarks/photon.py --size 48 --budget 8 --reference-spp 256 --rounds 1   # a smoke run

The work: ``fig29_caustics`` (the course box with fig. 29's glass sphere,
glass block, mirror sphere and semi-specular block; physical model, black
void) written by :func:`jaxrt.loaders.export_scene`, so Mitsuba renders the
very file jaxrt's scene came from. Two lights:

* **A, point light** (the preset's): a caustic through glass onto the
  diffuse floor is a path a path tracer cannot find. jaxrt ``photon`` (the
  preset's 65536 photons per pass, ``max_depth`` 8, progressive passes)
  against Mitsuba ``ptracer`` (``max_depth`` 8: light paths connected to the
  camera at every diffuse vertex), the one Mitsuba integrator that renders it.
* **B, a small area light**: the point light replaced by a one-sided
  Lambertian square of side ``--light-side`` facing down, of the same power
  (``L = P / (pi A)``), added to both files (the XML gets its ``<emitter
  type="area">``). Here a path tracer can find the caustic, through BSDF
  samples that happen to hit the small light: jaxrt ``photon`` against jaxrt
  ``path`` (MIS, ``max_depth`` 8), with Mitsuba ``ptracer`` alongside.

Reference: Mitsuba ``ptracer`` at ``--reference-spp`` light paths per pixel
(in runs of 64 with their own seeds), with each pixel's standard error from
the spread of the runs. The caustic region: pixels where the reference
exceeds Mitsuba ``path`` (which cannot see scene A's caustic; 256 samples
per pixel) by more than ``--mask-share`` of the 99th percentile of that
excess and by more than 4 of the reference's standard errors.

Error: the RMSE over the region's pixels and channels against the
reference, the reference's own noise taken out in quadrature
(``sqrt(max(rmse^2 - mean se^2, 0))``; both printed). Each contender's
curve is its error after each pass (jaxrt's progressive passes) or render
(Mitsuba: one render per sample count, doubling, each size first rendered
once untimed so its kernels are compiled) against the wall time since it
started; compiles and warm-ups are timed apart.
Contenders take turns, ``--rounds`` rounds with fresh seeds; the time of a
point is the median over rounds and its error the root mean square. Time to
reach an error: log-log interpolation along each curve; the ratio jaxrt /
other over the errors both reach is the result (the issue's target: at most
2/3 for jaxrt against ``ptracer``).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
os.environ.setdefault("JAXRT_CACHE_DIR", "off")

import jaxrt  # noqa: E402  (sets XLA flags before JAX starts)
from _harness import header, source_state  # noqa: E402

MAX_DEPTH = 8
REFERENCE_RUN = 64  # light paths per pixel of one reference run


def load() -> str:
    """The 1, 5 and 15 minute load averages, as text."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def small_light_preset(preset, side: float):
    """``preset`` with :func:`jaxrt.scenes.small_area_light` of side ``side``, and its radiance."""
    import dataclasses

    from jaxrt.scenes import small_area_light

    scene = small_area_light(preset.scene, side)
    radiance = tuple(float(x) for x in np.asarray(preset.scene.light.power, np.float64) / (np.pi * side * side))
    return dataclasses.replace(preset, name=preset.name + "_small_light", scene=scene), radiance


def with_area_emitter(xml: str, radiance) -> str:
    """The exported file with an ``<emitter type="area">`` on the shape of the emitter material
    (export writes jaxrt's emitter triangles as a black diffuse shape, the last mesh added)
    and without the point light."""
    shapes = list(re.finditer(r'<shape type="ply">.*?</shape>', xml, flags=re.S))
    last = shapes[-1]
    rgb = ", ".join(repr(x) for x in radiance)
    body = last.group(0).replace("</shape>", f'  <emitter type="area"><rgb name="radiance" value="{rgb}" />'
                                              "</emitter>\n  </shape>")
    xml = xml[: last.start()] + body + xml[last.end():]
    # jaxrt lights a scene with emitters by them alone; export still writes its point light
    return re.sub(r'\s*<emitter type="point">.*?</emitter>', "", xml, flags=re.S)


def rmse(image, reference, mask, ref_var) -> tuple[float, float]:
    """``(noise-corrected, raw)`` RMSE over the masked pixels' channels."""
    d2 = float(np.mean((image[mask] - reference[mask]) ** 2))
    return float(np.sqrt(max(d2 - ref_var, 0.0))), float(np.sqrt(d2))


def time_to(curve, err):
    """Seconds at which ``curve`` ([(seconds, error)], time increasing) first reaches ``err``
    (log-log interpolation), ``None`` if it never does."""
    for (t0, e0), (t1, e1) in zip(curve, curve[1:]):
        if e0 <= err:
            return t0
        if e1 <= err < e0:
            f = (np.log(e0) - np.log(err)) / (np.log(e0) - np.log(e1))
            return float(np.exp(np.log(t0) + f * (np.log(t1) - np.log(t0))))
    return curve[0][0] if curve and curve[0][1] <= err else None


def ratios(ours, theirs, n=12):
    """Time-to-error ratios ours / theirs over ``n`` errors (log-spaced) both curves reach."""
    lo = max(min(e for _, e in ours), min(e for _, e in theirs))
    hi = min(max(e for _, e in ours), max(e for _, e in theirs))
    if not lo < hi:
        return []
    out = []
    for err in np.exp(np.linspace(np.log(hi), np.log(lo), n)):
        a, b = time_to(ours, err), time_to(theirs, err)
        if a is not None and b is not None:
            out.append((float(err), a, b, a / b))
    return out


def merge_rounds(rounds):
    """Points of several rounds (same x: passes or spp) into [(median seconds, rms error, raw)]."""
    out = []
    for pts in zip(*rounds):
        out.append((float(np.median([p[0] for p in pts])), float(np.sqrt(np.mean([p[1] ** 2 for p in pts]))),
                    float(np.sqrt(np.mean([p[2] ** 2 for p in pts]))), pts[0][3]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=96, help="image side in pixels")
    ap.add_argument("--budget", type=float, default=30.0, help="seconds each contender's curve runs")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--reference-spp", type=int, default=2048, help="ptracer light paths per pixel of the reference")
    ap.add_argument("--light-side", type=float, default=0.1, help="scene B's square light, world units (box: 2)")
    ap.add_argument("--mask-share", type=float, default=0.25)
    ap.add_argument("--path-spp", type=int, default=4, help="jaxrt path: samples per progressive pass")
    ap.add_argument("--plot", default=None, help="write the time-against-error plot (PNG) here")
    ap.add_argument("--save", default=None, help="write the curves and references (.npz) here")
    args = ap.parse_args()

    import jax
    import drjit as dr
    import mitsuba as mi

    from jaxrt.integrators import photon
    from jaxrt.loaders import export_scene
    from jaxrt.progressive import progressive

    header("photon mapping: caustic RMSE against wall time (jaxrt photon, Mitsuba ptracer, jaxrt path)")
    mi.set_variant("llvm_ad_rgb")
    print(f"mitsuba {mi.__version__}, drjit {dr.__version__}, variant {mi.variant()}; {source_state()}")
    print(f"load average at start: {load()}\n")

    S = args.size
    a = jaxrt.get_preset("fig29_caustics", S, S)
    b, radiance = small_light_preset(a, args.light_side)
    folder = tempfile.mkdtemp(prefix="jaxrt-photon-bench-")
    xa = export_scene(a, os.path.join(folder, "a.xml"))[0]
    xb = export_scene(b, os.path.join(folder, "b.xml"))[0]
    with open(xb) as f:
        text = with_area_emitter(f.read(), radiance)
    with open(xb, "w") as f:
        f.write(text)
    scenes = {"A": (a, mi.load_file(xa)), "B": (b, mi.load_file(xb))}
    ptracer = mi.load_dict({"type": "ptracer", "max_depth": MAX_DEPTH})
    mpath = mi.load_dict({"type": "path", "max_depth": MAX_DEPTH})

    def m_render(msc, integrator, spp, seed):
        return np.asarray(mi.render(msc, integrator=integrator, spp=spp, seed=seed), np.float64)[..., :3]

    # references: ptracer runs; the region from scene A's caustic over Mitsuba path
    refs = {}
    t0 = time.perf_counter()
    runs = max(args.reference_spp // REFERENCE_RUN, 2)
    for key, (_, msc) in scenes.items():
        imgs = np.stack([m_render(msc, ptracer, REFERENCE_RUN, 10_000 + k) for k in range(runs)])
        refs[key] = (imgs.mean(0), imgs.var(0, ddof=1) / runs)
    path_ref = np.mean([m_render(scenes["A"][1], mpath, 64, 20_000 + k) for k in range(4)], 0)
    excess = (refs["A"][0] - path_ref).mean(-1)
    # a share of the 99th percentile, not of the peak: the focus of a caustic is a pixel or two
    # far brighter than the rest of it; and well above the two references' noise
    level = args.mask_share * np.quantile(excess, 0.99)
    noise = np.sqrt(refs["A"][1].mean(-1))
    mask = (excess > level) & (excess > 4 * noise)
    print(f"reference: Mitsuba ptracer, {runs} runs of {REFERENCE_RUN} light paths per pixel, {S}x{S}, "
          f"in {time.perf_counter() - t0:.0f} s; caustic region: {int(mask.sum())} pixels "
          f"(scene A's ptracer - path > {args.mask_share:g} of its 99th percentile, {level:.4f}, and > 4 "
          f"standard errors; peak {excess.max():.3f})")
    ref_var = {k: float(np.mean(v[1][mask])) for k, v in refs.items()}
    for k in refs:
        print(f"  scene {k}: the region's mean {refs[k][0][mask].mean():.4f}, the reference's own noise "
              f"(RMS standard error) {np.sqrt(ref_var[k]):.4f}")
    print()

    def err(key, image):
        return rmse(image, refs[key][0], mask, ref_var[key])

    # --- contenders: each returns [(seconds, error, raw error, x)] -------------------------------
    def jaxrt_photon(key, seed):
        p = scenes[key][0]
        out, start = [], time.perf_counter()
        for k, image, _ in photon.passes(p.scene, p.camera, p.settings, seed=seed, count=0):
            t = time.perf_counter() - start
            if k & (k - 1) == 0 or t >= args.budget:  # powers of two, and the last
                out.append((t, *err(key, image.astype(np.float64)), k))
            if t >= args.budget:
                return out

    def jaxrt_path(key, seed):
        p = scenes[key][0]
        s = p.settings.replace(integrator="path", spp=args.path_spp, max_depth=MAX_DEPTH)
        out = []
        for st in progressive(p.scene, p.camera, s, seed, seconds=args.budget):
            if st.passes & (st.passes - 1) == 0:
                out.append((st.seconds, *err(key, st.image.astype(np.float64)), st.samples))
        if out[-1][3] != st.samples:
            out.append((st.seconds, *err(key, st.image.astype(np.float64)), st.samples))
        return out

    warm = set()

    def mitsuba_ptracer(key, seed):
        msc = scenes[key][1]
        out, spp, total = [], 1, 0.0
        while total < args.budget / 2:  # the next render, twice as long, ends near the budget
            if (key, spp) not in warm:  # untimed: this size's kernels compiled (later rounds reuse them)
                m_render(msc, ptracer, spp, 30_000 + seed * 1000 + spp)
                warm.add((key, spp))
            start = time.perf_counter()
            image = m_render(msc, ptracer, spp, 40_000 + seed * 1000 + spp)
            total = time.perf_counter() - start
            out.append((total, *err(key, image), spp))
            spp *= 2
        return out

    # compiles and warm-ups, timed apart
    compile_s = {}
    for key in scenes:
        p = scenes[key][0]
        t = time.perf_counter()
        next(photon.passes(p.scene, p.camera, p.settings, seed=99, count=1))
        compile_s[f"jaxrt photon {key}"] = time.perf_counter() - t
        t = time.perf_counter()
        next(progressive(p.scene, p.camera, p.settings.replace(integrator="path", spp=args.path_spp,
                                                               max_depth=MAX_DEPTH), 99, spp=args.path_spp))
        compile_s[f"jaxrt path {key}"] = time.perf_counter() - t
    print("first pass (compile + one pass), s: " + ", ".join(f"{k} {v:.1f}" for k, v in compile_s.items()))

    contenders = {"A": {"jaxrt photon": jaxrt_photon, "Mitsuba ptracer": mitsuba_ptracer},
                  "B": {"jaxrt photon": jaxrt_photon, "jaxrt path": jaxrt_path, "Mitsuba ptracer": mitsuba_ptracer}}
    curves = {}
    for key, group in contenders.items():
        per = {name: [] for name in group}
        for r in range(args.rounds):
            for name, fn in group.items():
                per[name].append(fn(key, r + 1))
        for name, rounds in per.items():
            n = min(len(x) for x in rounds)
            curves[(key, name)] = merge_rounds([x[:n] for x in rounds])
    print(f"load average after timing: {load()}\n")

    for key in contenders:
        what = "point light" if key == "A" else f"square light of side {args.light_side:g}"
        print(f"## scene {key}: fig29_caustics, {what}, {S}x{S}, caustic-region RMSE (reference noise out; raw)")
        for (k, name), c in curves.items():
            if k != key:
                continue
            unit = "passes" if name == "jaxrt photon" else "spp"
            print(f"{name}: " + "; ".join(f"{x} {unit} {t:.2f} s {e:.4f} ({raw:.4f})" for t, e, raw, x in c))
        ours = [(t, e) for t, e, _, _ in curves[(key, "jaxrt photon")]]
        for other in contenders[key]:
            if other == "jaxrt photon":
                continue
            theirs = [(t, e) for t, e, _, _ in curves[(key, other)]]
            rs = ratios(ours, theirs)
            if not rs:
                print(f"time to the same error, jaxrt photon / {other}: no common error range")
                continue
            print(f"time to the same error, jaxrt photon / {other} (errors {rs[0][0]:.4f} .. {rs[-1][0]:.4f}): "
                  f"median {np.median([x[3] for x in rs]):.3f}, worst {max(x[3] for x in rs):.3f}, "
                  f"best {min(x[3] for x in rs):.3f}")
        print()
    # the photon mapper's own convergence: its last image against the reference (bias + noise)
    if args.save:
        np.savez(args.save, mask=mask, **{f"ref_{k}": v[0] for k, v in refs.items()},
                 **{f"{k}|{n}": np.asarray(c) for (k, n), c in curves.items()})
    if args.plot:
        plot(curves, args, S)
        print(f"plot: {args.plot}")


def plot(curves, args, S) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=False)
    style = {"jaxrt photon": ("C0", "o"), "Mitsuba ptracer": ("C3", "s"), "jaxrt path": ("C2", "^")}
    for ax, key, title in ((axes[0], "A", "A: point light"), (axes[1], "B", f"B: square light, side {args.light_side:g}")):
        for (k, name), c in curves.items():
            if k != key:
                continue
            colour, marker = style[name]
            t = [p[0] for p in c]
            e = [max(p[1], 1e-6) for p in c]
            ax.loglog(t, e, marker=marker, color=colour, label=name)
        ax.set_title(f"fig29_caustics, {title}")
        ax.set_xlabel("wall time, s")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    axes[0].set_ylabel("caustic-region RMSE against the reference")
    fig.suptitle(f"{S}x{S}, max_depth {MAX_DEPTH}; reference: Mitsuba ptracer, {args.reference_spp} light paths "
                 "per pixel", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.plot, dpi=110)


if __name__ == "__main__":
    main()
