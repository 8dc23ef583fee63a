"""Report §12 the JAX way: balance over devices, early termination, time against parallelism.

    python benchmarks/parallel.py                 # all three parts
    python benchmarks/parallel.py --part balance  # or: early, scaling
    python benchmarks/parallel.py --size 250 --repeats 3

* **balance** (issue 6, item 2): the §12.1 benchmark room (fig38) split over
  two devices as contiguous halves (the report's first scheme), as tiles of
  1024 pixels dealt round-robin, and as single pixels dealt in turn (what
  ``render_tiles(devices=...)`` does: tile ``k`` of ``T`` holds pixels
  ``k, k + T, ...``, and the devices take tiles from a shared queue, the
  report's work queue). Each device's share is timed alone on one device
  (the same executable for both shares), and counted in ray segments; the
  imbalance is the slowest share over the mean.
* **early** (item 6, §12.3): the final room with and without ``min_weight``.
* **scaling** (item 7, fig. 38): fig38 with and without jittered 16x
  anti-aliasing at 1 and 2 CPU threads (``taskset``) and 1 and 2 devices,
  each in a fresh process.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap

sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("JAXRT_CACHE_DIR", "off")

import jaxrt  # noqa: E402  (sets XLA flags before JAX starts)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _harness import header, median_ms, run_child, time_in_turns  # noqa: E402



SCHEMES = ("contiguous", "round-robin tiles", "dealt pixels")


def shares(n_pixels: int, tile: int, scheme: str) -> list[np.ndarray]:
    """Pixel ids of device 0 and device 1 under ``scheme``.

    ``contiguous``: the top and bottom halves (the report's first split);
    ``round-robin tiles``: blocks of ``tile`` pixels dealt in turn;
    ``dealt pixels``: pixel ``i`` to device ``i % 2``, what ``render_tiles``
    does with one tile per device (tile ``k`` of ``T`` holds pixels ``k, k + T, ...``).
    """
    ids = np.arange(n_pixels)
    if scheme == "contiguous":
        return [ids[: n_pixels // 2], ids[n_pixels // 2 :]]
    if scheme == "dealt pixels":
        return [ids[d::2] for d in range(2)]
    tiles = [ids[k : k + tile] for k in range(0, n_pixels, tile)]
    return [np.concatenate(tiles[d::2]) for d in range(2)]


def balance(size: int, repeats: int) -> None:
    p = jaxrt.get_preset("fig38", size, size)
    n = size * size
    tile = 1024
    s = p.settings

    @jax.jit
    def frame_part(scene, camera, ids):
        px = (ids % camera.width).astype(jnp.float32) + 0.5
        py = (ids // camera.width).astype(jnp.float32) + 0.5
        return jaxrt.render_points(scene, camera, s, px, py, ids, 0)

    @jax.jit
    def segments(scene, camera, ids):
        px = (ids % camera.width).astype(jnp.float32) + 0.5
        py = (ids // camera.width).astype(jnp.float32) + 0.5
        _, stats = jaxrt.render_points(scene, camera, s, px, py, ids, 0, return_stats=True)
        return stats.segments.sum()

    print(f"## balance: fig38 at {size}x{size}, 2 devices, tiles of {tile} pixels\n")
    print("| assignment | device 0 ms | device 1 ms | imbalance (max/mean) | segments 0 | segments 1 |")
    print("|---|---|---|---|---|---|")
    for scheme in SCHEMES:
        parts = shares(n, tile, scheme)
        m = max(len(q) for q in parts)
        padded = [jnp.asarray(np.pad(q, (0, m - len(q)), mode="edge"), jnp.int32) for q in parts]
        calls = {f"d{k}": (lambda q=q: frame_part(p.scene, p.camera, q).block_until_ready()) for k, q in enumerate(padded)}
        t = time_in_turns(calls, repeats=repeats, rounds=2)
        ms = [median_ms(t["d0"]), median_ms(t["d1"])]
        segs = [int(segments(p.scene, p.camera, jnp.asarray(q, jnp.int32))) for q in parts]
        print(f"| {scheme} | {ms[0]:.0f} | {ms[1]:.0f} | {max(ms) / np.mean(ms):.2f} | {segs[0]} | {segs[1]} |")
    print()


def early(size: int, repeats: int) -> None:
    print(f"## early termination (§12.3): the final room (fig39's scene) at {size}x{size}\n")
    print("| lights | min_weight | ms per frame | ray segments | speed-up |")
    print("|---|---|---|---|---|")
    for grid in ((1, 1, False), (4, 4, True)):
        scene = jaxrt.scenes.final_scene(*grid)
        camera = jaxrt.make_camera(size, size)
        base = jaxrt.Settings(max_bounces=20)
        rows = {}
        for mw in (1e-4, 0.0):
            s = base.replace(min_weight=mw)
            rows[mw] = s
        fns = {mw: jax.jit(lambda sc, c, s=s: jaxrt.render_image(sc, c, s)) for mw, s in rows.items()}
        calls = {mw: (lambda f=f: f(scene, camera).block_until_ready()) for mw, f in fns.items()}
        t = time_in_turns(calls, repeats=repeats, rounds=1)
        ids = jnp.arange(size * size, dtype=jnp.int32)
        segs = {}
        for mw, s in rows.items():
            run = jax.jit(lambda sc, c, s=s: jaxrt.render_pixels(sc, c, s, ids, 0, return_stats=True)[1].segments.sum())
            segs[mw] = int(run(scene, camera))
        for mw in (1e-4, 0.0):
            speed = median_ms(t[0.0]) / median_ms(t[mw])
            print(f"| {grid[0] * grid[1]}{' jittered' if grid[2] else ''} | {mw:g} | {median_ms(t[mw]):.0f} | "
                  f"{segs[mw]} | {speed:.2f}x |")
    print()


SCALING_CHILD = textwrap.dedent(
    """
    import os, time, numpy as np
    import jaxrt, jax
    aa = {aa!r}
    p = jaxrt.get_preset("fig38", {size}, {size})
    s = p.settings if aa == "none" or not hasattr(p.settings, "aa") else p.settings.replace(aa=aa)
    devices = jax.devices()[:{devices}]
    render = lambda: jaxrt.render_tiles(p.scene, p.camera, s, progress=False, devices=devices)
    render(); t = []
    for _ in range({repeats}):
        start = time.perf_counter(); render(); t.append(time.perf_counter() - start)
    print(np.median(t) * 1e3)
    """
)


def scaling(size: int, repeats: int, plot_path: str | None = None) -> None:
    print(f"## time against parallelism (fig. 38): fig38 at {size}x{size}, fresh process per cell\n")
    print("| anti-aliasing | threads (taskset) | devices | ms per frame |")
    print("|---|---|---|---|")
    results = {}
    for aa in ("none", "jittered:16"):
        for cores in ("0", "0,1"):
            for devices in (1, 2):
                env = {"XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}", "JAXRT_CACHE_DIR": "off"}
                code = SCALING_CHILD.format(aa=aa, size=size, devices=devices, repeats=repeats)
                ms = float(run_child(code, env=env, taskset=cores).strip().splitlines()[-1])
                results[aa, len(cores.split(",")), devices] = ms
                print(f"| {aa} | {len(cores.split(','))} | {devices} | {ms:.0f} |", flush=True)
    print()
    if plot_path:
        _plot_scaling(results, size, plot_path)


def _plot_scaling(results: dict, size: int, path: str) -> None:
    """Time against parallelism, one curve per anti-aliasing setting, like the report's fig. 38."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [(1, 1), (2, 1), (2, 2)]  # (threads, devices)
    labels = ["1 thread,\n1 device", "2 threads,\n1 device", "2 threads,\n2 devices"]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for aa, name in (("none", "no AA"), ("jittered:16", "jittered 16x on edges (work queue)")):
        ax.plot(range(len(steps)), [results[aa, t, d] / 1e3 for t, d in steps], marker="o", label=name)
    ax.set_xticks(range(len(steps)), labels)
    ax.set_ylabel("seconds per frame")
    ax.set_ylim(bottom=0)
    ax.set_title(f"fig. 38 scene, {size}x{size}, 1 light, 15 bounces", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"plot -> {path}\n")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--part", choices=("balance", "early", "scaling", "all"), default="all")
    parser.add_argument("--size", type=int, default=250)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--plot", default=None, help="scaling: write time against parallelism here (e.g. docs/parallel.png)")
    args = parser.parse_args()
    header("report §12: balance, early termination, parallelism")
    if args.part in ("balance", "all"):
        balance(args.size, args.repeats)
    if args.part in ("early", "all"):
        early(args.size, args.repeats)
    if args.part in ("scaling", "all"):
        scaling(args.size, args.repeats, args.plot)


if __name__ == "__main__":
    main()
