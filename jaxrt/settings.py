"""Static render settings: every field changes the compiled program.

``Settings`` is hashable and static under ``jax.jit``: image-independent
choices (integrator, intersector, shading model, bounce limits, sampling,
anti-aliasing). Numbers that only change values (light positions, colours,
the seed) live in the scene pytree or are arguments, and never recompile.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass

from .antialias import AntiAliasing, parse_aa
from .sampling import SAMPLERS
from .scene import SceneError

SHADINGS = ("flat", "direct")
METHODS = ("inverse", "moller-trumbore", "watertight")
MODELS = ("report", "physical")
BRANCHINGS = ("tree", "stochastic")
GRADIENTS = ("off", "interior")
STRATEGIES = ("mis", "light", "bsdf")
MAX_SPP = 1 << 16


class SettingsError(SceneError):
    """Settings that cannot be rendered; the message starts with the field's name."""


@dataclass(frozen=True)
class Settings:
    """Static render settings: each field changes the compiled program.

    Attributes:
      integrator: ``"auto"`` (the report's choice: ``whitted`` when a material
        continues rays, else ``direct``) or a name from
        :data:`jaxrt.integrators.REGISTRY` (``jaxrt integrators`` lists them).
      shading: ``"flat"`` (closest-primitive colour, fig. 2) or ``"direct"``
        (eq. 4-5).
      shadows: trace shadow rays (§4.2).
      method: triangle test, ``"inverse"`` (§1), ``"moller-trumbore"`` (§6) or
        ``"watertight"`` (edge functions that leave no crack on shared edges;
        for loaded meshes).
      kernel: the intersector, ``"auto"`` (the scene's BVH when it has one,
        else brute force) or a name from :data:`jaxrt.accel.REGISTRY`:
        ``"fast"`` (brute force, fast on XLA:CPU), ``"bvh"`` (the scene's
        bounding volume hierarchy) or ``"plain"`` (vmap of the one-ray
        reference functions).
      chunk_size: pixels traced together (rounded down to a multiple of 64, at least 64); bounds peak memory.
      model: ``"report"`` (the report's formulas, approximations included) or
        ``"physical"`` (Lambert ``rho / pi``, exact Fresnel).
      max_bounces: bounces after the camera ray (§7); a path still going
        after that returns the void colour.
      min_weight: rays carrying less than this share of a pixel stop (§12.3).
      branching: ``"tree"`` (``slots`` heaviest branches per pixel, exact
        while the ray tree fits) or ``"stochastic"`` (one branch drawn by
        weight, unbiased, ``spp`` paths per pixel).
      slots: ray slots per pixel for ``branching="tree"``.
      spp: paths per pixel for ``branching="stochastic"``.
      compact: after the first bounce trace only the live rays, depth by
        depth, in large batches, for groups of at most this many paths (a
        bound on the bounce loop's buffers: ``compact * slots`` rays); 0
        traces every slot of every path at every bounce (the dense reference).
      early_exit: stop a chunk's bounce loop once all its rays have ended
        (``False`` runs all ``max_bounces`` iterations, which reverse-mode
        differentiation needs).
      max_depth: path tracer (``integrator="path"``) path length in Mitsuba 3's
        meaning: ``-1`` unbounded (Russian roulette ends paths), ``1`` only
        emitters seen directly, ``2`` direct light, ``k`` paths of at most
        ``k`` segments.
      rr_depth: path tracer: Russian roulette from this depth on (Mitsuba's
        ``rr_depth``, default 5).
      strategy: path tracer: how direct light is estimated, ``"mis"``
        (light and BSDF sampling, power heuristic), ``"light"`` (light
        sampling only) or ``"bsdf"`` (BSDF sampling only; point lights are
        then never found).
      sampler: the random numbers of Monte Carlo integrators:
        ``"independent"`` (hashed) or ``"sobol"`` (Owen-scrambled Sobol).
      aa: anti-aliasing of edge pixels (§9), an :class:`AntiAliasing` or its
        text form: ``"none"``, ``"uniform"``, ``"jittered:16"``,
        ``"adaptive:3"`` (``":all"`` appended: every pixel).
      photons: photon mapper (``integrator="photon"``): photons emitted per pass.
      photon_passes: photon mapper: passes (each a camera pass and a photon pass)
        per render; per-pixel radii shrink from pass to pass.
      photon_radius: photon mapper: the initial gather radius (world units);
        ``0`` picks a hundredth of the scene's bounding radius.
      photon_alpha: photon mapper: the share of each pass's new photons a
        pixel keeps (Hachisuka and Jensen's alpha, in ``(0, 1)``, default 2/3);
        the radius shrinks as ``r^2 *= (N + alpha M) / (N + M)``.
      gradients: ``"off"`` (the forward renderer, bit for bit: hit distances
        carry no derivative and the bounce loops stop early) or
        ``"interior"`` (for ``jax.grad``: each ray's winning primitive is
        re-intersected differentiably, the bounce loop runs the dense form
        with a fixed trip count and a ``jax.checkpoint`` per depth; exact
        derivatives of every sample's value, zero across silhouettes: see
        :mod:`jaxrt.diff` for the visibility term and ``docs/gradients.md``).
    """

    integrator: str = "auto"
    shading: str = "direct"
    shadows: bool = True
    method: str = "moller-trumbore"
    kernel: str = "auto"
    chunk_size: int = 1 << 16
    model: str = "report"
    max_bounces: int = 10
    min_weight: float = 1e-4
    branching: str = "tree"
    slots: int = 8
    spp: int = 1
    compact: int = 16384
    early_exit: bool = True
    max_depth: int = -1
    rr_depth: int = 5
    strategy: str = "mis"
    sampler: str = "independent"
    aa: AntiAliasing | str = AntiAliasing()
    gradients: str = "off"
    photons: int = 1 << 16
    photon_passes: int = 16
    photon_radius: float = 0.0
    photon_alpha: float = 2.0 / 3.0

    def __post_init__(self):
        from . import accel, integrators

        # Read the registries now, not at import: a kind registered later is accepted.
        KERNELS = ("auto",) + tuple(accel.REGISTRY)
        NAMES = ("auto",) + tuple(integrators.REGISTRY)

        object.__setattr__(self, "aa", parse_aa(self.aa))  # one hashable form for the cache key
        for name, allowed in (
            ("integrator", NAMES), ("shading", SHADINGS), ("method", METHODS), ("kernel", KERNELS),
            ("model", MODELS), ("branching", BRANCHINGS), ("gradients", GRADIENTS), ("strategy", STRATEGIES),
            ("sampler", SAMPLERS),
        ):
            value = getattr(self, name)
            if not isinstance(value, str) or value not in allowed:
                raise SettingsError(f"{name}: unknown {name} {value!r}; use one of {', '.join(allowed)}")
        for name in ("shadows", "early_exit"):
            value = getattr(self, name)
            if not isinstance(value, (bool,)) and not (hasattr(value, "dtype") and value.dtype == bool):
                raise SettingsError(f"{name}: {value!r} is not True or False; use {name}=True or {name}=False")
            object.__setattr__(self, name, bool(value))
        ints = (
            ("chunk_size", 1, 1 << 22), ("max_bounces", 0, 1000), ("slots", 1, 256), ("spp", 1, MAX_SPP),
            ("compact", 0, 1 << 22), ("max_depth", -1, 100000), ("rr_depth", 1, 100000),
            ("photons", 64, 1 << 24), ("photon_passes", 1, 1 << 20),
        )
        for name, lo, hi in ints:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise SettingsError(f"{name}: {value!r} is not a whole number; use a whole number in {lo}..{hi}")
            if not lo <= value <= hi:
                raise SettingsError(f"{name}: {value!r} is out of range; use a whole number in {lo}..{hi}")
            object.__setattr__(self, name, int(value))  # numpy integers hash and print as ints
        for name, lo, hi in (("min_weight", 0.0, 1.0), ("photon_radius", 0.0, 1e6)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not lo <= value <= hi:
                raise SettingsError(f"{name}: {value!r} is out of range; use a number in [{lo}, {hi}]")
            object.__setattr__(self, name, float(value))

        if (isinstance(self.photon_alpha, bool) or not isinstance(self.photon_alpha, numbers.Real)
                or not 0.0 < self.photon_alpha < 1.0):
            raise SettingsError(f"photon_alpha: {self.photon_alpha!r} is out of range; use a number in (0, 1), "
                                "e.g. 2/3")
        object.__setattr__(self, "photon_alpha", float(self.photon_alpha))
        if self.integrator in ("path", "photon") and self.aa.enabled:
            who = "path tracer" if self.integrator == "path" else "photon mapper"
            raise SettingsError(f"aa: {self.aa} does not apply to the {who}, which samples each pixel's "
                                "area itself; use aa='none' and more spp")
        if not self.early_exit and self.max_depth < 0 and self.integrator == "path":
            raise SettingsError("max_depth: -1 (unbounded) needs early_exit=True; give a bound, e.g. max_depth=8")

    def replace(self, **changes) -> "Settings":
        """A copy with some fields replaced, validated like the constructor."""
        return dataclasses.replace(self, **changes)


