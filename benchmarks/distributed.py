"""Issue 19: one frame over several processes (jax.distributed, gloo), strong scaling and communication.

    python benchmarks/distributed.py                       # fig39 at 96x96, 2 rounds, 3 frames each
    python benchmarks/distributed.py --size 96 --repeats 3 --rounds 2

The final room (fig39: glass, mirrors, 16x jittered anti-aliasing of edges)
rendered by ``jaxrt.distributed.render_frame`` (what ``jaxrt render
--coordinator ...`` runs) in three set-ups, each a fresh set of processes
on loopback, taking turns round after round so their ratio holds on a
shared machine:

* ``1 process``: one process, one CPU device, both cores (XLA's thread pool);
* ``1 process, 1 core``: the same pinned to core 0 (``taskset``): one core's rate;
* ``2 processes``: two processes, one pinned to each core, one device each.

Each process renders one frame untimed (compile, or a cache load, plus the
render: printed as "first frame"), then ``--repeats`` frames; every frame
starts at a barrier, so its time is the slowest process's. Per frame it
records the seconds rendering its own tiles, waiting at the gather for the
slowest process, and moving the data (``process_allgather``), and the bytes
each process receives. The image of each set-up is compared to the
``1 process`` image (max abs difference, expected 0). A reduced size keeps
the run to a few minutes on this machine; the projection to 4000x4000 on
16 hosts scales the measured per-pixel rates.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

WORKER = r"""
import json, os, sys, time
sys.path.insert(0, {root!r})
from jaxrt import distributed
cluster = distributed.initialize("127.0.0.1:{port}", {n}, int(sys.argv[1]), peer_timeout=120)
import jaxrt, jax, numpy as np
from jaxrt._cache import enable_compilation_cache
if {cache!r}: enable_compilation_cache({cache!r})
p = jaxrt.get_preset("fig39", {size}, {size})
count = [0]
def frame():
    count[0] += 1
    cluster.client.wait_at_barrier(f"bench/{{count[0]}}", 3600_000)  # every process starts the frame together
    cluster.gathers.clear(); cluster.render_seconds.clear()
    t = time.perf_counter()
    image = distributed.render_frame(p.scene, p.camera, p.settings, cluster, tile_size={tile}, progress=False)
    return time.perf_counter() - t, image
first, image = frame()
rows = []
for _ in range({repeats}):
    seconds, image = frame()
    rows.append(dict(seconds=seconds, render=sum(cluster.render_seconds.values()),
                     wait=sum(g[2] for g in cluster.gathers), move=sum(g[3] for g in cluster.gathers),
                     bytes=sum(g[1] for g in cluster.gathers), gathers=[list(g) for g in cluster.gathers]))
out = dict(process=cluster.process_id, first=first, rows=rows)
if cluster.is_main:
    np.save({image_path!r}, image)
print("RESULT " + json.dumps(out), flush=True)
"""

SETUPS = {  # name -> cores per process (None: not pinned)
    "1 process": [None],
    "1 process, 1 core": ["0"],
    "2 processes": ["0", "1"],
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_setup(name, cores, args, folder, round_no):
    n = len(cores)
    image_path = os.path.join(folder, f"{name.replace(' ', '_').replace(',', '')}_{round_no}.npy")
    code = WORKER.format(root=ROOT, port=free_port(), n=n, size=args.size, tile=args.tile, repeats=args.repeats,
                         cache=args.cache, image_path=image_path)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=1", JAX_PLATFORMS="cpu",
               PYTHONPATH=ROOT)
    procs = []
    for i, core in enumerate(cores):
        cmd = ([f"taskset", "-c", core] if core is not None else []) + [sys.executable, "-c", code, str(i)]
        procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    results = []
    for p in procs:
        out, err = p.communicate(timeout=3600)
        lines = [line for line in out.splitlines() if line.startswith("RESULT ")]
        if p.returncode != 0 or not lines:
            raise SystemExit(f"{name}: a worker failed ({p.returncode}):\n{err[-3000:]}")
        results.append(json.loads(lines[0][7:]))
    return results, image_path


def main():
    import numpy as np

    from _harness import header

    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--tile", type=int, default=1152, help="pixels per tile (96x96: 8 tiles, 4 a process)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--cache", default=os.path.join(ROOT, ".jax_cache"),
                        help="persistent compilation cache ('' for none: every first frame compiles)")
    args = parser.parse_args()
    header(f"Distributed rendering (issue 19): fig39 at {args.size}x{args.size}, 1 and 2 processes")
    with open("/proc/cpuinfo") as f:
        flags = next((line.split(":", 1)[1].split() for line in f if line.startswith("flags")), [])
    width = "avx512f (512-bit)" if "avx512f" in flags else "avx2 (256-bit)" if "avx2" in flags else "no avx2"
    print(f"vector width: {width}; load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"size {args.size}x{args.size}, tile {args.tile} px, {args.repeats} timed frames after one untimed, "
          f"{args.rounds} rounds, set-ups in turns; cache {args.cache or 'off'}")
    print()
    folder = tempfile.mkdtemp(prefix="jaxrt-dist-bench-")
    per = {name: [] for name in SETUPS}
    firsts = {name: [] for name in SETUPS}
    images = {name: [] for name in SETUPS}
    for r in range(args.rounds):
        for name, cores in SETUPS.items():
            t = time.perf_counter()
            results, image_path = run_setup(name, cores, args, folder, r)
            print(f"round {r + 1}: {name}: {time.perf_counter() - t:.1f} s with start-up", flush=True)
            per[name].append(results)
            firsts[name].append(max(res["first"] for res in results))
            images[name].append(np.load(image_path))
    print()
    reference = images["1 process"][0]
    med = {}
    print("| set-up | frame s (median) | first frame s (compile or cache load + render) | render s | "
          "wait at gather s | moving data s | bytes received per process per frame | max abs diff to 1 process |")
    print("|---|---|---|---|---|---|---|---|")
    for name in SETUPS:
        frames = [row for results in per[name] for row in results[0]["rows"]]  # process 0's view
        every = [row for results in per[name] for res in results for row in res["rows"]]
        seconds = float(np.median([row["seconds"] for row in frames]))
        med[name] = seconds
        render = float(np.median([row["render"] for row in every]))
        wait = float(np.median([row["wait"] for row in every]))
        move = float(np.median([row["move"] for row in every]))
        moved = int(np.median([row["bytes"] for row in every]))
        diff = max(float(np.abs(im - reference).max()) for im in images[name])
        print(f"| {name} | {seconds:.2f} | {np.median(firsts[name]):.1f} | {render:.2f} | {wait:.3f} | "
              f"{move:.4f} | {moved:,} | {diff:g} |")
    print()
    print(f"speed-up, 2 processes (one a core) over 1 process (both cores): "
          f"{med['1 process'] / med['2 processes']:.2f}x")
    print(f"speed-up, 2 processes over 1 process pinned to 1 core: "
          f"{med['1 process, 1 core'] / med['2 processes']:.2f}x (2.00 would be perfect)")
    gathers = per["2 processes"][0][0]["rows"][0]["gathers"]
    print("gathers of one frame (2 processes, process 0): " + "; ".join(
        f"{phase}: {b:,} B in {move * 1e3:.1f} ms after {wait * 1e3:.0f} ms waiting"
        for phase, b, wait, move in gathers))
    # Projection: the measured one-core rate, scaled to 4000x4000 on 16 hosts.
    px = args.size * args.size
    core_s_per_px = med["1 process, 1 core"] / px
    big = 4000 * 4000
    print()
    print(f"one core: {core_s_per_px * 1e6:.1f} us per pixel of fig39 (AA included) at this size")
    for cores in (2, 32):
        hosts = 16
        render = big * core_s_per_px / (hosts * cores)
        print(f"projection, 16 hosts x {cores} cores, 4000x4000: {render:.0f} s rendering if it scales as "
              f"measured here; gather {big * 12 * (hosts - 1) / hosts / 1e6:.0f} MB into each process "
              f"(~{big * 12 / 1.25e9:.2f} s at 10 Gbit/s)")


if __name__ == "__main__":
    main()
