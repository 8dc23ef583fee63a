"""The XLA workaround in jaxrt._xla is in force, and why it is needed."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np

import jaxrt

REPRO = textwrap.dedent(
    """
    import numpy as np, jax, jax.numpy as jnp
    rng = np.random.default_rng(0)
    a, b = (jnp.asarray(rng.normal(size=(30, 3)), jnp.float32) for _ in range(2))
    d = jnp.asarray(rng.normal(size=(4096, 3)), jnp.float32)
    got = np.asarray(jax.jit(lambda a, b, d: -jnp.sum(a[None] * (d[:, None] * b[None]), -1))(a, b, d))
    want = -np.einsum("tk,nk,tk->nt", *(np.asarray(x, np.float64) for x in (a, d, b)))
    print(np.abs(got - want).max())
    """
)


def _max_error(xla_flags: str) -> float:
    env = dict(os.environ, XLA_FLAGS=xla_flags, JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", REPRO], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def test_flag_is_set_in_this_process():
    assert jaxrt._xla.YNN_OFF in os.environ["XLA_FLAGS"]


def test_minimal_reproduction_is_right_in_this_process():
    rng = np.random.default_rng(0)
    a, b = (jnp.asarray(rng.normal(size=(30, 3)), jnp.float32) for _ in range(2))
    d = jnp.asarray(rng.normal(size=(4096, 3)), jnp.float32)
    got = np.asarray(jax.jit(lambda a, b, d: -jnp.sum(a[None] * (d[:, None] * b[None]), -1))(a, b, d))
    want = -np.einsum("tk,nk,tk->nt", *(np.asarray(x, np.float64) for x in (a, d, b)))
    # three float32 products summed: a few ulps of values of size ~10
    np.testing.assert_allclose(got, want, atol=1e-4)


def test_flag_fixes_the_reproduction_in_a_fresh_process():
    assert _max_error(jaxrt._xla.YNN_OFF) < 1e-4
    # Without the flag jaxlib 0.10.2 is off by tens. A later jaxlib may fix
    # it; then this documents that the workaround can be dropped, and the
    # assertion should be flipped with the version noted.
    if jax.__version__.startswith("0.10."):
        assert _max_error("") > 1.0
