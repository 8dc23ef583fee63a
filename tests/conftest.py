"""Test set-up: two CPU devices and the persistent compilation cache, before JAX starts.

Two host devices let the suite test sharding without a GPU (one CPU device
already uses both cores, so this is for correctness, not speed). The cache
keeps CI's compile time down across test processes and reruns.
"""

import gc
import os
import pathlib

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import jaxrt  # noqa: E402,F401  (sets jaxrt's XLA flags before JAX starts)
import jax  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

from jaxrt._cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache(os.environ.get("JAXRT_TEST_CACHE", pathlib.Path(__file__).parent.parent / ".jax_cache"))

# Jitted code has a compile on first call; hypothesis' per-example deadline
# would flag that as flakiness.
settings.register_profile("jaxrt", deadline=None, print_blob=True)
settings.load_profile("jaxrt")

assert jax.device_count() == 2 or "xla_force_host_platform_device_count" not in os.environ["XLA_FLAGS"], (
    "tests expect two CPU devices; something imported jax before conftest set XLA_FLAGS"
)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop a module's compiled programs once it has run.

    Every executable JAX keeps holds memory mappings (its code, its constants,
    buffers above malloc's mmap threshold). Kept for the whole suite they
    reached Linux's limit of 65 530 mappings per process near its end, and
    LLVM then failed with "Cannot allocate memory" inside a compile (seen: 20 000
    mappings after test_antialias alone, 1 200 after clearing). Later modules
    that need a program again load it from the persistent cache.
    """
    yield
    jax.clear_caches()
    gc.collect()
