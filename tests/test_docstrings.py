"""Every public name has a docstring, so the API reference (docs/_hooks.py) has no empty entries.

Public: every module under ``jaxrt/`` with no underscore-led part in its
dotted name; in each, the names of its ``__all__`` or, without one, the
functions and classes it defines whose names do not start with ``_``; in
each such class, the methods and properties its body defines. A method
that overrides a documented base method inherits its docstring (as
``inspect.getdoc`` and ``help`` show it). ``jaxrt.__all__`` is also checked
as the site's generator (griffe) sees it, which covers constants: they need
an attribute docstring (a string literal right after the assignment).
"""

import importlib
import inspect
import pathlib
import pkgutil
import types

import griffe

import jaxrt

ROOT = pathlib.Path(__file__).parent.parent


def public_modules() -> list[str]:
    return sorted(
        m.name for m in pkgutil.walk_packages(jaxrt.__path__, "jaxrt.")
        if not any(part.startswith("_") for part in m.name.split("."))
    )


def _members(module: types.ModuleType):
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n, o in vars(module).items() if not n.startswith("_")
                 and (inspect.isfunction(o) or inspect.isclass(o)) and o.__module__ == module.__name__]
    for name in names:
        obj = getattr(module, name)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            yield name, obj


def missing_docstrings(module: types.ModuleType) -> list[str]:
    """Dotted names in ``module`` that have no docstring (see the module docstring for which)."""
    out = [] if (module.__doc__ or "").strip() else [module.__name__]
    for name, obj in _members(module):
        if not (inspect.getdoc(obj) or "").strip() or (inspect.isclass(obj) and obj.__doc__ is None):
            out.append(f"{module.__name__}.{name}")
        if inspect.isclass(obj) and obj.__module__ == module.__name__:
            for attr, raw in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(raw, (staticmethod, classmethod)):
                    raw = raw.__func__
                if isinstance(raw, property) or inspect.isfunction(raw):
                    if not (inspect.getdoc(getattr(obj, attr) if not isinstance(raw, property) else raw) or "").strip():
                        out.append(f"{module.__name__}.{name}.{attr}")
    return out


def test_public_modules_are_found():
    mods = public_modules()
    for expected in ("jaxrt.camera", "jaxrt.render", "jaxrt.materials.glass", "jaxrt.accel.brute", "jaxrt.cli"):
        assert expected in mods
    assert not [m for m in mods if "._" in m]


def test_every_public_module_function_class_and_method_has_a_docstring():
    missing = [name for m in public_modules() for name in missing_docstrings(importlib.import_module(m))]
    assert not missing, f"{len(missing)} public names without a docstring: {missing}"


def test_every_name_in_jaxrt_all_has_a_docstring_as_the_site_sees_it():
    package = griffe.load("jaxrt", search_paths=[str(ROOT)])
    missing = []
    for name in jaxrt.__all__:
        obj = package[name]
        target = obj.final_target if obj.is_alias else obj
        if not (target.docstring and target.docstring.value.strip()):
            missing.append(f"{name} ({target.path})")
    assert not missing, missing


def test_the_check_finds_what_is_missing():
    """The checker itself: an undocumented function, class, method and property are all reported."""
    mod = types.ModuleType("jaxrt_fake", "A module with gaps.")

    def documented():
        """Here."""

    def bare():
        pass

    class Thing:
        """A class."""

        def method(self):
            pass

        @property
        def prop(self):
            return 1

        def fine(self):
            """Documented."""

    class Bare:
        pass

    for obj in (documented, bare, Thing, Bare):
        obj.__module__ = "jaxrt_fake"
        setattr(mod, obj.__name__, obj)
    assert sorted(missing_docstrings(mod)) == [
        "jaxrt_fake.Bare", "jaxrt_fake.Thing.method", "jaxrt_fake.Thing.prop", "jaxrt_fake.bare",
    ]
