"""The default scene's direct-light frame, one speed-up undone at a time, in one run.

    python benchmarks/direct_light.py                 # 500 x 500, 1 and 16 spp
    python benchmarks/direct_light.py --size 256 --rounds 3

The frame of ``benchmarks/peers.py`` (default scene, ``model="physical"``,
no ambient, one shadow ray per camera ray; ``aa="jittered:16:all"`` for 16
spp) on one device, compiled once per variant and timed in turns:

* ``final``: what ``jaxrt.render`` runs;
* ``no camera culling``: every triangle in every chunk's closest-hit loop
  (the intersector ignores the ``rows=`` hint, as one without the
  ``camera_culling`` capability does; ``jaxrt.accel.culling.camera_keep``);
* ``no shadow culling``: every triangle in the shadow loop (the
  ``viewer=`` hint ignored; ``jaxrt.accel.culling.shadow_keep``);
* ``two hash chains per sample`` (16 spp only): the jittered offsets drawn as
  before ``sampling.uniform_pair``, two five-round hash chains per sample
  (other random numbers, so another image of the same expectation).

(The ``(N, 3) arrays`` rows of earlier runs timed the vector integrator
``report.radiance``; every vector is a ``jaxrt.vec.V3`` now and that
integrator is gone, so there is nothing left to switch back to.)

Each row gives the median wall time of ``--repeats`` back-to-back frames
(each batch after one untimed frame), ``--rounds`` rounds, the process's CPU
time per frame (both threads; what a shared machine disturbs least), compile
time, and the error against ``benchmarks/peers.py``'s float64 references.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
os.environ.setdefault("JAXRT_CACHE_DIR", "off")

import jaxrt  # noqa: E402  (sets XLA flags before JAX starts)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from _harness import compile_time, header, source_state, time_in_turns  # noqa: E402
from peers import errors, reference_image  # noqa: E402

from jaxrt import accel, antialias, sampling  # noqa: E402

_render_module = importlib.import_module("jaxrt.render")  # the module (``jaxrt.render`` is the function)


def _two_chain_offsets(n, seed, pixel, k):
    """The jittered offsets before ``sampling.uniform_pair``: one 5-round chain per axis."""
    rows, cols = antialias.grid_shape(n)
    ux = sampling.uniform(seed, pixel, k + 1, 0, 2)
    uy = sampling.uniform(seed, pixel, k + 1, 0, 3)

    def axis(cell, u, count):
        cell = cell.astype(jnp.float32)
        below = jnp.nextafter((cell + 1) / count, jnp.float32(0))
        return jnp.clip((cell + u) / count, cell / count, below)

    return axis(k % cols, ux, cols), axis(k // cols, uy, rows)


@contextlib.contextmanager
def patched(*changes):
    old = [(obj, name, getattr(obj, name)) for obj, name, _ in changes]
    for obj, name, value in changes:
        setattr(obj, name, value)
    try:
        yield
    finally:
        for obj, name, value in old:
            setattr(obj, name, value)


class _WithoutHints(accel.BruteForce):
    """The fast intersector with the culling hints (``rows=``, ``viewer=``) ignored, as an
    intersector without the ``camera_culling`` / ``shadow_culling`` capability ignores them."""

    def __init__(self, method, *, camera=True, shadow=True):
        super().__init__(method)
        self.use_rows, self.use_viewer = camera, shadow
        dropped = {"camera_culling"} if not camera else set()
        self.capabilities = self.capabilities - dropped - ({"shadow_culling"} if not shadow else set())

    def closest(self, scene, o, d, rows=None):
        return super().closest(scene, o, d, rows if self.use_rows else None)

    def occluded(self, scene, o, d, t_max, viewer=None):
        return super().occluded(scene, o, d, t_max, viewer if self.use_viewer else None)


def _intersector(**culling):
    """``make_intersector`` as ``jaxrt.render`` calls it at trace time, the fast kernel without some culling."""
    original = accel.make_intersector

    def make(kernel="fast", method="moller-trumbore"):
        return _WithoutHints(method, **culling) if kernel == "fast" else original(kernel, method)

    return (_render_module, "make_intersector", make)


VARIANTS = {
    "final": (),
    "no camera culling": (_intersector(camera=False),),
    "no shadow culling": (_intersector(shadow=False),),
    "two hash chains per sample": ((antialias, "jittered_offset", _two_chain_offsets),),
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=500)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--reference-side", type=int, default=4)
    args = parser.parse_args()
    header("default scene, direct light: one speed-up undone at a time")
    print(source_state(), "\n")

    n = args.size
    preset = jaxrt.get_preset("cornell", n, n)
    scene = preset.scene.replace(ambient=jnp.zeros(3))
    base = preset.settings.replace(model="physical")
    side = args.reference_side
    offsets = [((i + 0.5) / side, (j + 0.5) / side) for i in range(side) for j in range(side)]
    print(f"float64 references ({side}x{side} points per pixel, and pixel centres) ...\n", flush=True)
    area_ref = reference_image(n, offsets)
    centre_ref = reference_image(n, [(0.5, 0.5)])

    print("| spp | variant | ms/frame (median) | CPU ms/frame | compile s | MAE vs area ref | MAE vs centre ref |")
    print("|---|---|---|---|---|---|---|")
    for spp in (1, 16):
        settings = base if spp == 1 else base.replace(aa="jittered:16:all")
        runs = {}
        for name, changes in VARIANTS.items():
            if spp == 1 and "hash" in name:
                continue  # pixel centres: no random numbers, the same program as "final"
            with patched(*changes):  # only tracing needs the patch
                frame = jax.jit(lambda s, c, settings=settings: jaxrt.render_image(s, c, settings))
                seconds, compiled = compile_time(frame, scene, preset.camera)
            runs[name] = (compiled, seconds, np.asarray(compiled(scene, preset.camera)))
        calls = {name: (lambda f=compiled: f(scene, preset.camera).block_until_ready())
                 for name, (compiled, _, _) in runs.items()}
        cpu = {}
        wall = time_in_turns(calls, repeats=args.repeats, rounds=args.rounds, cpu=cpu)
        for name, (_, seconds, image) in runs.items():
            centre = f"{errors(image, centre_ref)[0]:.2e}" if spp == 1 else "-"
            print(f"| {spp} | {name} | {np.median(wall[name]) * 1e3:.1f} | {np.median(cpu[name]) * 1e3:.1f} | "
                  f"{seconds:.2f} | {errors(image, area_ref)[0]:.2e} | {centre} |", flush=True)


if __name__ == "__main__":
    main()
