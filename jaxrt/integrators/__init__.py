"""Integrators: how camera rays become colour. One protocol, one registry.

An integrator is an object with a ``name``, a one-line ``description``,
``supports(scene, settings) -> None | reason`` (static: may it render this?)
and ``radiance(scene, o, d, ctx, return_stats=False)``: the colour of rays
``o + t d`` (:class:`jaxrt.vec.V3`; ``o`` shared by all camera rays) as a
``V3`` of ``(N,)`` arrays, and per-ray :class:`Stats` when asked. It reaches
geometry only through ``ctx.intersector`` (:mod:`jaxrt.accel`) and materials
only through :mod:`jaxrt.materials` (see :mod:`jaxrt.integrators.local`), so
new intersectors and materials need no change here.

Registered: ``direct`` (report §2-§6, §11), ``whitted`` (§7-§10, §12) and
``path`` (global illumination, physical model only; never chosen by ``auto``)
and ``photon`` (stochastic progressive photon mapping: caustics, physical model only).
``Settings(integrator="auto")`` keeps the report's choice: ``whitted`` when a
material of the scene continues rays (mirror, glass, semi-specular), else
``direct``. ``docs/architecture.md`` says how to add one.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

from .._types import Array


class Context(NamedTuple):
    """What an integrator gets besides the scene and the rays.

    ``settings``: the static :class:`jaxrt.Settings`; ``intersector``: from
    :func:`jaxrt.accel.make_intersector`; ``seed`` (uint32), ``pixel (N,)``
    and ``sample`` (scalar or ``(N,)``) key every random number; ``rows``:
    ``(camera, y_lo, y_hi)`` when the rays are camera rays through those image
    rows (a culling hint), else ``None``; ``viewer``: the ``(3,)`` point the
    rays start from when they share one (a culling hint for shadow rays).
    """

    settings: Any
    intersector: Any
    seed: Array
    pixel: Array
    sample: Any = 0
    rows: Any = None
    viewer: Array | None = None


class Stats(NamedTuple):
    """Per-pixel diagnostics: deepest bounce reached and ray segments traced."""

    depth: Array  # (N,) int32
    segments: Array  # (N,) int32


class Integrator(Protocol):
    """What every integrator provides: camera rays in, colour out (see ``docs/architecture.md``)."""

    name: str
    description: str

    def supports(self, scene, settings) -> str | None:
        """``None`` if it can render ``scene`` with ``settings``, else the reason it cannot."""
        ...

    def radiance(self, scene, o, d, ctx: Context, return_stats: bool = False):
        """Colour of rays ``o + t d`` as a :class:`V3` of ``(N,)``, and :class:`Stats` if ``return_stats``.

        ``o`` is a ``V3`` of ``(N,)`` arrays or of three scalars (a shared origin);
        ``ctx`` carries the settings, the intersector and the random keys.
        """
        ...


#: An integrator may also define ``frame(scene, camera, settings, seed) -> (H, W, 3)``: a whole
#: frame at once, which :func:`jaxrt.render.render_image` then calls instead of chunking
#: ``radiance`` (the photon mapper: each photon pass is shared by every pixel of the frame,
#: not traced again per chunk).


from .direct import Direct  # noqa: E402
from .local import continues  # noqa: E402
from .path import Path  # noqa: E402
from .photon import Photon  # noqa: E402
from .whitted import Whitted  # noqa: E402

#: Integrators by name (``Settings.integrator``, ``jaxrt render --integrator``).
REGISTRY: dict[str, Integrator] = {i.name: i for i in (Direct(), Whitted(), Path(), Photon())}

#: Names ``Settings.integrator`` accepts.
NAMES = ("auto",) + tuple(REGISTRY)


def choose(scene, settings) -> Integrator:
    """The integrator ``settings.integrator`` names; ``"auto"``: ``whitted`` when a material of
    the scene continues rays, else ``direct`` (static, so a diffuse scene compiles no loop)."""
    from ..scene import SceneError

    name = settings.integrator
    if name == "auto":
        name = "whitted" if continues(scene) else "direct"
    integrator = REGISTRY[name]
    reason = integrator.supports(scene, settings)
    if reason is not None:
        raise SceneError(f"integrator: {name} cannot render this scene: {reason}")
    return integrator


__all__ = ["Context", "Direct", "Integrator", "NAMES", "Path", "Photon", "REGISTRY", "Stats", "Whitted", "choose"]
