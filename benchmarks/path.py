"""jaxrt ``path`` against Mitsuba 3 ``path`` (``llvm_ad_rgb``) on the course box with its area light.

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so \\
        flock /tmp/jaxrt-bench.lock python benchmarks/path.py --size 128 --reference-spp 4096
    python benchmarks/path.py --size 16 --write-reference tests/data/path_cornell16.npz

The work: preset ``cornell-path`` (the course box, Lambertian surfaces, the
ceiling opening closed by a one-sided Lambertian emitter of radiance
``P / (pi A)``), max depth 8, Russian roulette from depth 5, a box pixel
filter, independent samples. Mitsuba gets the same triangles (two-sided
diffuse, as jaxrt's surfaces are seen from both sides), the emitter with a
black BSDF, its ``path`` integrator with ``max_depth=8, rr_depth=5``.

Measured, in one run:

* **accuracy**: a converged Mitsuba reference (``--reference-spp``); jaxrt
  at ``--spp`` with its per-pixel standard error from its passes: the
  relative mean error and the share of pixels beyond 3 standard errors
  (about 0.3 % for agreeing renderers, the reference's own noise included);
* **time against error**: RMSE against the reference after each jaxrt pass,
  against wall time (compile apart), and Mitsuba's RMSE and time at 4, 16,
  64 spp (alternating runs, medians of ``--rounds``); the spp-to-time ratio
  at Mitsuba's 64-spp RMSE.

``--write-reference`` stores a small Mitsuba reference (mean and standard
error per pixel) for ``tests/test_path.py``'s per-block z-test.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
os.environ.setdefault("JAXRT_CACHE_DIR", "off")

import jaxrt  # noqa: E402
from _harness import header  # noqa: E402
from peers import _write_ply  # noqa: E402


def mitsuba_path_scene(mi, scene, camera, folder: str, spp: int, max_depth: int = 8):
    """The course box with its area light as a Mitsuba scene (``path`` integrator)."""
    tris = np.asarray(scene.triangles.vertices, np.float64)
    mats = np.asarray(scene.triangles.material)
    params = scene.materials.params
    fov = float(np.degrees(2 * np.arctan(camera.width / 2 / float(camera.focal))))
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": max_depth, "rr_depth": 5},
        "sensor": {
            "type": "perspective", "fov": fov, "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(origin=np.asarray(camera.position).tolist(),
                                                      target=(np.asarray(camera.position) + [0, 0, 1]).tolist(),
                                                      up=[0, -1, 0]),
            "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
    }
    for m in np.unique(mats):
        path = os.path.join(folder, f"material{m}.ply")
        kind = scene.materials.kinds[m]
        t = tris[mats == m]
        if kind == "emitter":
            # Mitsuba's triangle normal is cross(v1 - v0, v2 - v0), jaxrt's cross(v2 - v0, v1 - v0):
            # swap two corners so the one-sided emitter faces the same way.
            _write_ply(path, t[:, [0, 2, 1]])
            d[f"mesh{m}"] = {
                "type": "ply", "filename": path, "face_normals": True,
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}},
                "emitter": {"type": "area", "radiance": {"type": "rgb",
                                                         "value": np.asarray(params["radiance"][m]).tolist()}},
            }
        else:
            _write_ply(path, t)
            d[f"mesh{m}"] = {
                "type": "ply", "filename": path, "face_normals": True,
                "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {
                    "type": "rgb", "value": np.asarray(params["albedo"][m]).tolist()}}},
            }
    return mi.load_dict(d)


def mitsuba_reference(mi, mscene, spp: int, runs: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and per-pixel standard error of ``runs`` renders of ``spp`` (seeds 1000..)."""
    imgs = np.stack([np.asarray(mi.render(mscene, spp=spp, seed=1000 + k), np.float64)[..., :3]
                     for k in range(runs)])
    return imgs.mean(0), imgs.std(0, ddof=1) / np.sqrt(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--spp", type=int, default=64, help="jaxrt samples per pixel for the accuracy rows")
    ap.add_argument("--pass-spp", type=int, default=4)
    ap.add_argument("--reference-spp", type=int, default=4096)
    ap.add_argument("--reference-runs", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--write-reference", default=None, metavar="FILE.npz")
    ap.add_argument("--accuracy-only", action="store_true", help="skip the timing rows (no lock needed)")
    ap.add_argument("--plot", default=None, metavar="FILE.png", help="write the RMSE-against-time plot")
    args = ap.parse_args()

    import drjit as dr
    import mitsuba as mi

    from jaxrt.progressive import _pass_jit

    mi.set_variant("llvm_ad_rgb")
    header("jaxrt path against Mitsuba 3 path, course box with its area light")
    print(f"mitsuba {mi.__version__}, drjit {dr.__version__}, variant {mi.variant()}\n")
    p = jaxrt.get_preset("cornell-path", args.size, args.size)
    with tempfile.TemporaryDirectory() as folder:
        mscene = mitsuba_path_scene(mi, p.scene, p.camera, folder, args.reference_spp)
        t = time.perf_counter()
        ref, ref_se = mitsuba_reference(mi, mscene, args.reference_spp // args.reference_runs, args.reference_runs)
        print(f"reference: Mitsuba {args.reference_spp} spp in {args.reference_runs} runs, "
              f"{time.perf_counter() - t:.1f} s; mean {ref.mean():.5f}")
        if args.write_reference:
            np.savez_compressed(args.write_reference, mean=ref.astype(np.float32), se=ref_se.astype(np.float32),
                                spp=args.reference_spp, size=args.size)
            print(f"wrote {args.write_reference}")

        settings = p.settings.replace(spp=args.pass_spp)
        seed = np.uint32(0)
        t = time.perf_counter()
        np.asarray(_pass_jit(p.scene, p.camera, settings, seed, np.uint32(0)))
        print(f"jaxrt compile + first pass: {time.perf_counter() - t:.1f} s\n")

        # Accuracy: jaxrt at --spp, per-pixel standard error from its passes.
        n_pass = max(2, args.spp // args.pass_spp)
        passes = []
        curve = []
        t0 = time.perf_counter()
        for k in range(n_pass):
            passes.append(np.asarray(_pass_jit(p.scene, p.camera, settings, seed, np.uint32(k)), np.float64))
            mean = np.mean(passes, 0)
            curve.append(((k + 1) * args.pass_spp, time.perf_counter() - t0, np.sqrt(np.mean((mean - ref) ** 2))))
        passes = np.stack(passes)
        mean = passes.mean(0)
        se = passes.std(0, ddof=1) / np.sqrt(n_pass)
        z = (mean - ref) / np.sqrt(se**2 + ref_se**2 + 1e-20)
        rel = (mean.mean() - ref.mean()) / ref.mean()
        rel_se = np.sqrt((se**2).mean() + (ref_se**2).mean()) / np.sqrt(mean.size) / ref.mean()
        print(f"accuracy at {n_pass * args.pass_spp} spp: relative mean error {rel:+.4%} "
              f"(standard error {rel_se:.4%}); pixels beyond 3 standard errors {np.mean(np.abs(z) > 3):.2%} "
              f"(0.27 % expected)\n")

        _lanes(p, settings, curve)
        if args.accuracy_only:
            return
        # Time against error, alternating: each round renders Mitsuba at 4, 16 and 64 spp, then
        # jaxrt's passes (the same seeds, so the same RMSE after each pass); medians over rounds.
        m_rows = {}
        for spp in (4, 16, 64):
            mi.render(mscene, spp=spp, seed=1)  # warm-up (its kernels compile)
        j_times = []
        for r in range(args.rounds):
            for spp in (4, 16, 64):
                t = time.perf_counter()
                img = np.asarray(mi.render(mscene, spp=spp, seed=r + 2), np.float64)[..., :3]
                m_rows.setdefault(spp, []).append((time.perf_counter() - t, np.sqrt(np.mean((img - ref) ** 2))))
            t0, times = time.perf_counter(), []
            for k in range(n_pass):
                np.asarray(_pass_jit(p.scene, p.camera, settings, seed, np.uint32(k)))
                times.append(time.perf_counter() - t0)
            j_times.append(times)
            print(f"round {r + 1}: Mitsuba 64 spp {m_rows[64][-1][0]:.3f} s, jaxrt {n_pass * args.pass_spp} spp "
                  f"{times[-1]:.3f} s; load average {os.getloadavg()[0]:.1f}")
        curve = [(spp, float(np.median([tt[k] for tt in j_times])), err)
                 for k, (spp, _, err) in enumerate(curve)]
        print(f"\n{args.rounds} rounds; times are medians over rounds\n")
        print("| renderer | spp | time (s) | RMSE |\n|---|---|---|---|")
        for spp, rows in m_rows.items():
            print(f"| Mitsuba path | {spp} | {np.median([a for a, _ in rows]):.3f} | "
                  f"{np.median([b for _, b in rows]):.5f} |")
        for spp, secs, err in curve:
            if spp in (4, 16, 64) or spp == curve[-1][0]:
                print(f"| jaxrt path | {spp} | {secs:.3f} | {err:.5f} |")
        if args.plot:
            _plot(args.plot, curve, m_rows, args.size)
        target = np.median([b for _, b in m_rows[64]])
        m_time = np.median([a for a, _ in m_rows[64]])
        reached = [secs for _, secs, err in curve if err <= target]
        if reached:
            print(f"\nMitsuba 64 spp: RMSE {target:.5f} in {m_time:.3f} s; jaxrt reaches it in {reached[0]:.3f} s "
                  f"(ratio {m_time / reached[0]:.2f})")
        else:
            print(f"\nMitsuba 64 spp: RMSE {target:.5f} in {m_time:.3f} s; jaxrt did not reach it in "
                  f"{curve[-1][1]:.3f} s ({curve[-1][0]} spp, RMSE {curve[-1][2]:.5f})")


def _lanes(p, settings, curve):
    """Rays per second and the share of lanes doing useful work at each depth.

    One 1-spp frame with the integrator's per-pixel stats: ``depth`` is the
    deepest segment a path traced (0: the camera ray only). At depth ``d`` a
    chunk extends its ``n_d`` live paths in ``ceil(n_d / TRACE_BATCH)``
    batches of ``TRACE_BATCH`` lanes; useful lanes are ``n_d`` of those.
    Each segment is one closest-hit ray and (at a non-delta hit) one shadow
    ray, so rays/s counts segments twice, an upper bound.
    """
    import jax

    from jaxrt.integrators.path import TRACE_BATCH
    from jaxrt.render import chunk_layout, render_pixels

    one = settings.replace(spp=1)
    n = p.camera.width * p.camera.height
    _, chunk = chunk_layout(n, one.chunk_size)  # the frame's own chunks
    fn = jax.jit(lambda ids: render_pixels(p.scene, p.camera, one, ids, 0, return_stats=True)[1])
    depth = np.concatenate([np.asarray(fn(np.arange(a, min(a + chunk, n), dtype=np.int32)).depth)
                            for a in range(0, n, chunk)])
    segments = int((depth + 1).sum())
    print(f"1-spp frame: {segments:,} segments over {n:,} paths ({segments / n:.2f} per path), "
          f"deepest {depth.max()}")
    print("| depth | live paths | batches | useful lanes |\n|---|---|---|---|")
    useful = lanes = 0
    for d in range(int(depth.max()) + 1):
        live = [int((depth[a:a + chunk] >= d).sum()) for a in range(0, n, chunk)]
        batches = sum(-(-k // TRACE_BATCH) for k in live)
        useful, lanes = useful + sum(live), lanes + batches * TRACE_BATCH
        print(f"| {d} | {sum(live):,} | {batches} | {sum(live) / max(batches * TRACE_BATCH, 1):.1%} |")
    print(f"all depths: {useful / lanes:.1%} of lanes useful")
    spp_done, secs, _ = curve[-1]
    per_spp = secs / spp_done
    print(f"rays/s at {spp_done} spp: {segments / per_spp / 1e6:.2f} M segments/s "
          f"({2 * segments / per_spp / 1e6:.2f} M rays/s counting a shadow ray per segment)\n")


def _plot(path, curve, m_rows, size):
    """RMSE against wall time (log-log): jaxrt after each pass, Mitsuba's medians at 4, 16, 64 spp."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ax.loglog([c[1] for c in curve], [c[2] for c in curve], "o-", ms=3, label="jaxrt path (after each pass)")
    m = [(spp, np.median([a for a, _ in r]), np.median([b for _, b in r])) for spp, r in m_rows.items()]
    ax.loglog([x[1] for x in m], [x[2] for x in m], "s--", label="Mitsuba 3 path (llvm_ad_rgb)")
    for spp, t, e in m:
        ax.annotate(f"{spp} spp", (t, e), textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set_xlabel("wall time, compile excluded (s)")
    ax.set_ylabel("RMSE against the converged reference")
    ax.set_title(f"cornell-path {size}x{size}, max depth 8")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
