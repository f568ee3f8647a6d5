"""Test configuration: float64 everywhere (never set on library import)."""

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "standard")

# The entry points' XLA:CPU setting (one kernel per scalar closed loop), before any JAX computation.
from jaxforce._xla.flags import apply  # noqa: E402

apply(fast=True)
