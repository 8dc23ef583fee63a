"""XLA CPU flags jaxrt needs, applied before JAX creates its CPU backend.

jaxlib 0.10.2 routes some broadcast-multiply-reduce fusions to YNNPACK
(``__ynn_fusion``), and for mid-sized batches (about 1.5k to 33k rows) that
path returns wrong numbers: ``-sum(a * (d * b), -1)`` over ``d (4096, 3)``
and ``a, b (30, 3)`` is off by tens while the same program on 256-row chunks,
or on 65536 rows, is right. Ray/triangle determinants are exactly this shape,
so whole frames came out scrambled. An empty
``--xla_cpu_experimental_ynn_fusion_type=`` turns the YNNPACK fusions off
(the generic CPU emitter is used instead). ``tests/test_xla_flags.py`` keeps the
minimal reproduction, so the day a jaxlib fixes it the workaround can go.
"""

from __future__ import annotations

import os
import warnings

YNN_OFF = "--xla_cpu_experimental_ynn_fusion_type="


def apply_xla_flags() -> bool:
    """Add jaxrt's XLA flags to ``XLA_FLAGS``; returns False if JAX's backend already started."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_experimental_ynn_fusion_type" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {YNN_OFF}".strip()
    try:
        from jax._src import xla_bridge

        started = bool(getattr(xla_bridge, "_backends", {}))
    except Exception:  # private API moved: assume the flag took effect
        started = False
    if started and "xla_cpu_experimental_ynn_fusion_type" not in flags:
        warnings.warn(
            "jaxrt was imported after JAX started its CPU backend, so XLA_FLAGS could not turn off "
            "YNNPACK fusions, which give wrong results in jaxlib 0.10.x. Import jaxrt first, or set "
            f"XLA_FLAGS='{YNN_OFF}' before starting Python.",
            RuntimeWarning,
            stacklevel=3,
        )
        return False
    return True
