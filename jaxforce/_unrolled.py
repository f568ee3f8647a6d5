"""Sums over short trailing axes written as explicit additions.

XLA:CPU hands a batched reduction (``jnp.sum``, a vector ``@``) to a library
kernel (YNNPACK) that costs several times the plain elementwise loop when the
reduced axis is short (3 RBF coordinates, 28 RBF weights) and the batch is
large: in a vmapped sweep it was ~40 % of the controller's time
(docs/performance.md). Written as a chain of additions over slices, the sum
fuses into the surrounding elementwise kernel instead.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array


@jax.custom_jvp
def sum_last(x: Array) -> Array:
    """``x.sum(-1)`` as a left-to-right chain of additions (the order of a plain loop), shape ``x.shape[:-1]``.

    For short axes only (the chain is unrolled in the traced program). The
    derivative is the ordinary ``jnp.sum``: differentiating the chain itself
    would transpose each slice into a padded full-size array (quadratic work
    in the backward pass), whereas the transpose of a sum is a broadcast.
    """
    n = x.shape[-1]
    if n == 0:
        return x.sum(-1)
    out = x[..., 0]
    for i in range(1, n):
        out = out + x[..., i]
    return out


@sum_last.defjvp
def _sum_last_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    return sum_last(x), jnp.sum(t, axis=-1)


def dot_last(a: Array, b: Array) -> Array:
    """``(a * b).sum(-1)`` with :func:`sum_last`: an inner product over a short trailing axis."""
    return sum_last(a * b)
