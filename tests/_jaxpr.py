"""Inspecting traced programs: which named scopes a compiled frame contains."""

from __future__ import annotations

import re

import jax


def _sub_jaxprs(params):
    for p in params.values():
        items = p if isinstance(p, (tuple, list)) else (p,)
        for item in items:
            if hasattr(item, "eqns"):
                yield item
            elif hasattr(item, "jaxpr") and hasattr(item.jaxpr, "eqns"):
                yield item.jaxpr


def name_stacks(jaxpr) -> set[str]:
    """Every name stack (``jax.named_scope`` path) in ``jaxpr`` and its sub-jaxprs."""
    out = set()
    for eqn in jaxpr.eqns:
        out.add(str(eqn.source_info.name_stack))
        for sub in _sub_jaxprs(eqn.params):
            out |= name_stacks(sub)
    return out


def scopes_of(fn, *args, **static) -> set[str]:
    """All scope names in the jaxpr of ``fn(*args, **static)``.

    Stacks read like ``vmap(vmap(sphere_test))/direct_light``; every identifier
    in them counts.
    """
    closed = jax.make_jaxpr(lambda *a: fn(*a, **static))(*args)
    names = set()
    for stack in name_stacks(closed.jaxpr):
        names |= set(re.findall(r"[A-Za-z_]\w*", stack))
    return names
