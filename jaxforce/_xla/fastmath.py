"""A vectorisable float64 logarithm, and the power ``x**p = exp(p log x)`` built on it.

XLA:CPU (jaxlib 0.10) inlines ``exp``, ``tanh`` and ``sqrt`` as vector code,
but lowers the float64 ``log`` to a call of the C library's scalar ``log``.
A fused kernel that contains such a call is not vectorised at all, so every
other operation in it runs one element at a time too. With a swept
Hunt-Crossley exponent that is the kernel of every RK4 stage.

:func:`log_positive` computes the same function from the IEEE-754 fields with
operations XLA vectorises: write ``x = 2**k m`` with ``m`` in
``[sqrt(1/2), sqrt(2))``, then ``log m = 2 atanh(s)``, ``s = (m - 1)/(m + 1)``
(``|s| <= 0.172``), summed as the series ``2 s sum_j s**(2j) / (2j + 1)`` up to
``j = 11`` (truncation below 3e-17 relative), plus ``k log 2`` in two parts.
Measured against ``numpy.log`` over ``[2**-1022, 1.8e308]``: at most 3 ulp.
Derivative: ``1/x`` (a custom JVP, so gradients do not see the bit operations).
float32 (and other types) use ``jnp.log``, which XLA already vectorises.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array, lax

_LN2_HI = 6.93147180369123816490e-01  # log 2 rounded to 32 significant bits: k * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10  # log 2 - _LN2_HI
_SQRT_HALF_BITS = 0x3FE6A09E667F3BCD  # float64 bits of sqrt(1/2)
_ONE_BITS = 0x3FF0000000000000  # float64 bits of 1.0
_MANTISSA = 0x000FFFFFFFFFFFFF
_TINY = 2.0**-1022  # smallest normal float64
_SERIES = tuple(2.0 / (2 * j + 1) for j in range(12))  # 2 atanh(s) / s = sum_j c_j (s^2)^j


def _log_f64(x: Array) -> Array:
    # Shifting the bits by (1 - sqrt(1/2)) in exponent units makes the exponent
    # field k of the shifted number the one with m = x / 2**k in [sqrt(1/2), sqrt(2)).
    bits = lax.bitcast_convert_type(x, jnp.int64) + jnp.int64(_ONE_BITS - _SQRT_HALF_BITS)
    k = (bits >> 52) - 1023
    m = lax.bitcast_convert_type((bits & jnp.int64(_MANTISSA)) + jnp.int64(_SQRT_HALF_BITS), jnp.float64)
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    series = _SERIES[-1]
    for c in _SERIES[-2::-1]:
        series = series * z + c
    kf = k.astype(jnp.float64)
    out = kf * _LN2_HI + (s * series + kf * _LN2_LO)
    # As jnp.log does on XLA:CPU, which treats subnormal inputs as zero: -inf
    # below the smallest normal number, inf at inf, nan at nan.
    out = jnp.where(x < _TINY, -jnp.inf, out)
    return jnp.where(jnp.isfinite(x) | (x < _TINY), out, x)


@jax.custom_jvp
def log_positive(x: Array) -> Array:
    """``log(x)`` for ``x > 0`` (any other input: unspecified), vectorisable in float64."""
    if jnp.result_type(x) == jnp.float64:
        return _log_f64(x)
    return jnp.log(x)


@log_positive.defjvp
def _log_positive_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    return log_positive(x), t / x


def pow_positive(x: Array, p: Array) -> Array:
    """``x ** p`` for ``x > 0`` as ``exp(p log x)``.

    Cheaper than ``jnp.power``, which also handles negative bases and integer
    exponents (cases that cannot occur here); relative difference ~1e-15.
    """
    return jnp.exp(p * log_positive(x))
