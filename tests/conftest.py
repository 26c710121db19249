"""Shared test set-up.

The whole test session runs with jax_enable_x64 on, so the oracles compare in float64;
float32 behaviour is tested with explicit float32 robots and inputs (`robot32`).
Switching x64 per test would recompile every jitted function each time.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

import ur5jax  # noqa: E402


@pytest.fixture(scope="session")
def robot64():
    return ur5jax.load_robot(dtype=jnp.float64)


@pytest.fixture(scope="session")
def robot32():
    return ur5jax.load_robot(dtype=jnp.float32)
