"""Materials: one interface, one module per kind, one registry.

A material kind is a :class:`Material` subclass in a module of this package,
listed once in :data:`REGISTRY`. It declares the parameters it reads
(:class:`Param`: a column of the scene's material table, validated when the
scene is built) and answers, for a batch of hits (:class:`Interaction`, all
component arrays):

* :meth:`Material.lobes`: what a Whitted-style integrator needs (report
  §4-§10): the weight of the local (diffuse) colour, the weights of the
  mirror-reflected and refracted rays, and light emitted;
* :meth:`Material.sample`, :meth:`Material.eval`, :meth:`Material.pdf`: the
  BSDF queries of a path tracer (in the spirit of pbrt-v4's BxDF and
  Mitsuba 3's BSDF): a sampled direction with its weight
  ``f cos / pdf``, pdf and delta flag; ``f cos`` for a given direction; its pdf.

Integrators loop over the kinds present in a scene (a static fact), so a
scene compiles only the materials it uses, and adding a kind touches no
integrator: see ``docs/architecture.md`` ("Add a material").

Both shading models go through the same kinds: ``model="report"`` uses the
report's formulas (its eq. 12 transmittance, ``rho (D + N)``),
``model="physical"`` Lambert's ``rho / pi`` and the exact Fresnel terms.
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple

import jax.numpy as jnp

from .._types import Array
from ..optics import Refraction
from ..vec import V3


class Param(NamedTuple):
    """One material parameter: a column (``size`` 1) or three (a linear RGB colour)."""

    name: str
    size: int
    default: Any
    lo: float
    hi: float
    doc: str
    #: The fix a validation error suggests (``""``: "use a number in [lo, hi]").
    fix: str = ""


class Interaction(NamedTuple):
    """What a material sees at a batch of hits (every leaf ``(B,)``).

    ``srf`` is the :class:`jaxrt.shading.Surface`; ``d`` the incoming unit
    direction; ``model`` the static shading model; ``refraction`` the
    :class:`Refraction` when the scene has a refractive kind, else ``None``;
    ``scene`` the scene (for emitters that show the light's power).
    """

    srf: Any
    d: V3
    model: str
    refraction: Refraction | None
    scene: Any

    def param(self, name: str):
        """Parameter ``name`` of each hit's material (see :meth:`jaxrt.shading.Surface.param`)."""
        return self.srf.param(name)


class Lobes(NamedTuple):
    """A material's answer to a Whitted integrator; ``None`` means zero (no code traced).

    ``local``: weight of the local colour (direct light and ambient on the
    diffuse albedo); ``reflect``, ``refract``: weights of the two delta
    children; ``emitted``: a colour that replaces the shaded one (a light's
    surface).
    """

    local: Array | None = None
    reflect: Array | None = None
    refract: Array | None = None
    emitted: V3 | None = None


class BSDFSample(NamedTuple):
    """A sampled direction ``wi`` with ``weight = f cos / pdf`` (``f`` for delta lobes), its ``pdf``
    (0 for a delta lobe) and whether it is a delta (specular) lobe.

    ``eta``: the relative index ``n_to / n_from`` of a refraction (1 for a
    reflection), as Mitsuba 3's ``BSDFSample3f.eta``. The weight of a
    refraction in radiance transport already holds the ``1 / eta^2`` radiance
    scaling; a path tracer multiplies its Russian-roulette throughput by the
    product of ``eta^2`` to undo it (``docs/path-tracing.md``).
    """

    direction: V3
    weight: V3
    pdf: Array
    delta: Array
    eta: Any = 1.0


class Material:
    """The interface every kind answers (class attributes are static facts)."""

    #: Kind name used in scenes (``make_material(kind=...)``) and scene files.
    name: ClassVar[str]
    #: The parameters this kind reads.
    params: ClassVar[tuple[Param, ...]] = ()
    #: Spawns secondary rays in a Whitted integrator (mirror, glass): a scene
    #: with none compiles no bounce loop.
    continues: ClassVar[bool] = False
    #: Needs the refraction geometry (:class:`Refraction`).
    refracts: ClassVar[bool] = False
    #: Named parameter sets a scene may give instead of numbers: ``{field: {name: {param: value}}}``,
    #: e.g. conductors' ``metal="gold"`` (expanded by :func:`jaxrt.make_scene`; explicit
    #: parameters win over the preset's).
    presets: ClassVar[dict[str, dict[str, dict[str, Any]]]] = {}

    def lobes(self, it: Interaction) -> Lobes:
        """The Whitted answer for a batch of hits: :class:`Lobes` (local, reflect, refract, emitted)."""
        raise NotImplementedError

    def sample(self, it: Interaction, u1: Array, u2: Array, u3: Array | None = None) -> BSDFSample:
        """Sample a direction from uniform numbers ``u1, u2`` ``(B,)``: a :class:`BSDFSample`.

        ``u3`` is a third uniform for kinds that choose a lobe after sampling a
        microfacet (``rough_dielectric``); an integrator that has one passes it,
        otherwise those kinds derive it from ``u1, u2`` (:func:`third_uniform`).
        Every other kind ignores it.
        """
        raise NotImplementedError

    def eval(self, it: Interaction, wi: V3) -> V3:
        """``f cos`` for the given unit direction ``wi`` (a :class:`V3` of ``(B,)``); 0 for delta lobes."""
        raise NotImplementedError

    def pdf(self, it: Interaction, wi: V3) -> Array:
        """``(B,)`` the solid-angle pdf with which :meth:`sample` picks ``wi`` (0 for delta lobes)."""
        raise NotImplementedError

    def smooth_share(self, it: Interaction) -> Array:
        """``(B,)`` the probability that :meth:`sample` draws a non-delta lobe.

        The photon mapper makes a pixel's visible point where it does, and divides by this
        share so that a material with both kinds of lobe (``semi_specular``, ``plastic``) gets
        its whole non-delta part. The default, 1, is right for kinds whose lobes are all
        non-delta. Kinds whose lobes are all delta are never a visible point, so their value is
        never read; a kind that mixes lobes overrides it (``Blend`` from its two kinds').
        """
        return jnp.ones_like(it.d.x)


def third_uniform(u1: Array, u2: Array) -> Array:
    """A uniform in ``[0, 1)`` from the bits of two others, for a kind that needs a third
    number when the integrator passed only two: a :func:`jaxrt.sampling.hash_ints` of
    their float32 bit patterns, so it is decorrelated from both and the same on
    every run."""
    import jax

    from ..sampling import hash_ints

    bits = hash_ints(jax.lax.bitcast_convert_type(u1.astype("float32"), "uint32"),
                     jax.lax.bitcast_convert_type(u2.astype("float32"), "uint32")) >> 8
    return bits.astype("float32") * (1.0 / (1 << 24))


from .blend import Blend  # noqa: E402
from .conductor import Conductor, RoughConductor  # noqa: E402
from .dielectric import Dielectric, RoughDielectric  # noqa: E402
from .diffuse import Diffuse, diffuse_colour  # noqa: E402
from .emitter import Emitter  # noqa: E402
from .glass import Glass, GlassFresnel  # noqa: E402
from .mirror import Mirror  # noqa: E402
from .plastic import Plastic  # noqa: E402
from .semi_specular import SemiSpecular  # noqa: E402

#: Every material kind by name: the report's in its order, then the physical ones (issue 14).
REGISTRY: dict[str, Material] = {m.name: m for m in (
    Diffuse(), Mirror(), Glass(), GlassFresnel(), SemiSpecular(), Emitter(),
    Conductor(), RoughConductor(), Dielectric(), RoughDielectric(), Plastic(), Blend(),
)}

#: The kind names (``make_material(kind=...)``).
KINDS = tuple(REGISTRY)


def get(kind: str) -> Material:
    """The registered material ``kind``."""
    return REGISTRY[kind]


def columns() -> dict[str, tuple[int, int]]:
    """Every parameter of every registered kind: ``name -> (first column, size)`` in the table."""
    out: dict[str, tuple[int, int]] = {}
    at = 0
    for m in REGISTRY.values():
        for p in m.params:
            if p.name not in out:
                out[p.name] = (at, p.size)
                at += p.size
    return out


def params() -> dict[str, Param]:
    """Every parameter by name (the first kind to declare a name defines it)."""
    out: dict[str, Param] = {}
    for m in REGISTRY.values():
        for p in m.params:
            out.setdefault(p.name, p)
    return out


def column(name: str) -> tuple[int, int]:
    """``(first column, size)`` of parameter ``name`` in the material table."""
    return columns()[name]
