"""Write ``pinned.npz``: small renders of a few presets, the images later code must keep.

Run from the repository root at the commit whose images are to be pinned::

    python tests/data/make_pinned.py

``tests/test_pinned.py`` renders the same cases and compares. The cases cover
each integrator path the renderer has: flat and direct light, both triangle
methods and both kernels, spheres, mirrors, glass (tree and stochastic
branching, both models), edge anti-aliasing, uniform and jittered light
grids and the final room.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import jaxrt  # noqa: F401  (before JAX: sets XLA flags)
import numpy as np

SIZE = 48

#: name -> (preset, settings changes, seed)
CASES = {
    "cornell": ("cornell", {}, 0),
    "fig02": ("fig02", {}, 0),
    "fig13_inverse": ("fig13", {"method": "inverse"}, 0),
    "fig15_plain": ("fig15", {"kernel": "plain"}, 0),
    "fig16": ("fig16", {}, 0),
    "fig17_smoked": ("fig17_smoked", {}, 0),
    "fig25": ("fig25", {}, 3),
    "fig29": ("fig29", {}, 0),
    "fig29_physical_dense": ("fig29", {"model": "physical", "compact": 0}, 0),
    "fig29_stochastic": ("fig29", {"model": "physical", "branching": "stochastic", "spp": 4}, 5),
    "fig29_plain": ("fig29", {"kernel": "plain"}, 0),
    "fig33": ("fig33", {}, 0),
    "fig37": ("fig37", {}, 1),
    "fig37_plain": ("fig37", {"kernel": "plain"}, 1),
    "fig39": ("fig39", {}, 2),
}


def render_case(name: str) -> np.ndarray:
    preset, changes, seed = CASES[name]
    p = jaxrt.get_preset(preset, SIZE, SIZE)
    return np.asarray(jaxrt.render(p.scene, p.camera, p.settings.replace(**changes), seed))


def main() -> None:
    out = Path(__file__).with_name("pinned.npz")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    images = {}
    for name in CASES:
        images[name] = render_case(name)
        print(name, float(images[name].mean()), file=sys.stderr)
    np.savez_compressed(out, commit=np.asarray(commit), **images)
    print(f"wrote {out} at {commit}", file=sys.stderr)


if __name__ == "__main__":
    main()
