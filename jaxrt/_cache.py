"""JAX's persistent compilation cache, in a per-user folder.

Compiling a frame costs about a second; a second process with the cache on
loads the executable instead. ``JAXRT_CACHE_DIR`` overrides the folder and
``JAXRT_CACHE_DIR=off`` (or ``jaxrt render --no-cache``) turns it off.
"""

from __future__ import annotations

import os
from pathlib import Path


def default_cache_dir() -> Path | None:
    env = os.environ.get("JAXRT_CACHE_DIR")
    if env is not None:
        return None if env.lower() in ("", "0", "off", "none") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "jaxrt" / "xla"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on the persistent cache at ``path`` (default :func:`default_cache_dir`); returns it."""
    import jax

    folder = Path(path) if path is not None else default_cache_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home must not stop a render; it only costs compile time
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
