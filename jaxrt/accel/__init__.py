"""Intersectors: one protocol, declared capabilities, one registry (report §1, §5, §6).

An intersector answers batched ray queries over a scene. Rays are
:class:`jaxrt.vec.V3`: directions three ``(N,)`` arrays, origins three
``(N,)`` arrays or three scalars (rays sharing one origin, as camera and
shadow rays do, which lets a kernel fold the origin into per-primitive
constants). What an intersector can do it declares in ``capabilities``:

``closest``
    ``closest(scene, o, d, rows=None) -> Hit(t (N,), prim (N,))``, ``t = inf``
    and ``prim = -1`` on a miss.
``occluded``
    ``occluded(scene, o, d, t_max, viewer=None) -> (N,) bool``: any hit with
    ``0 < t < t_max``.
``bundles``
    ``rect_candidates(scene, o, rect)`` and ``occluded_to_rect(scene, o, rect,
    u, v, candidates)``: shadow segments from each of ``P`` points to ``L``
    points of a parallelogram light, traced as one bundle per point (§11).
    Without it, area lights trace ``P * L`` separate segments through
    ``occluded``.
``camera_culling``, ``shadow_culling``
    the ``rows=`` and ``viewer=`` hints are used to skip primitives no ray can
    meet. Without them the hints are accepted and ignored: they never change
    an answer.

:func:`make_intersector` is the one place that chooses an implementation:
``"fast"`` (:class:`jaxrt.accel.brute.BruteForce`, every ray against every
primitive, fast on XLA:CPU) or ``"plain"`` (:class:`jaxrt.accel.reference.Reference`,
the ``vmap`` of the one-ray tests, the oracle). ``docs/architecture.md`` says
how to add one and which tests it must pass.
"""

from __future__ import annotations

from typing import Protocol

from .._types import Array
from ..geometry import Hit
from ..vec import V3
from .brute import BruteForce
from .bvh import BVHIntersector
from .reference import Reference

#: Capabilities an intersector may declare (see the module docstring).
CAPABILITIES = frozenset({"closest", "occluded", "bundles", "camera_culling", "shadow_culling"})


class Intersector(Protocol):
    """What every intersector provides (``bundles`` adds two methods, see the module docstring)."""

    name: str
    capabilities: frozenset

    def closest(self, scene, o: V3, d: V3, rows=None) -> Hit:
        """The closest hit of rays ``o + t d``: ``Hit(t, prim)`` of ``(N,)``, ``t = inf`` and
        ``prim = -1`` on a miss. ``rows``: optional culling hint (camera rows), ignorable."""
        ...

    def occluded(self, scene, o: V3, d: V3, t_max: Array, viewer=None) -> Array:
        """``(N,)`` bool: whether anything lies on the open segments ``o + t d``, ``0 < t < t_max``
        (shadow rays). ``viewer``: optional culling hint (the camera position), ignorable."""
        ...


#: Intersector classes by the name ``Settings.kernel`` takes; each is built with the triangle method.
REGISTRY: dict[str, type] = {"fast": BruteForce, "bvh": BVHIntersector, "plain": Reference}

#: Names ``Settings.kernel`` accepts: ``"auto"`` and the registry's.
KERNELS = ("auto",) + tuple(REGISTRY)


def make_intersector(kernel: str = "auto", method: str = "moller-trumbore", scene=None) -> Intersector:
    """The intersector named ``kernel`` for triangle ``method`` (what ``Settings.kernel`` names).

    ``"auto"`` is ``"bvh"`` for a ``scene`` that carries a hierarchy
    (:func:`jaxrt.scene.make_scene` builds one from
    :data:`jaxrt.scene.BVH_MIN_TRIANGLES` triangles on) and ``"fast"`` otherwise.
    """
    if kernel == "auto":
        kernel = "bvh" if getattr(scene, "bvh", None) is not None else "fast"
    try:
        cls = REGISTRY[kernel]
    except KeyError:
        raise ValueError(f"kernel: unknown intersector {kernel!r}; use one of {', '.join(KERNELS)}") from None
    return cls(method)


__all__ = ["BVHIntersector", "BruteForce", "CAPABILITIES", "Intersector", "KERNELS", "REGISTRY", "Reference", "make_intersector"]
