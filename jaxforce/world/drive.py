"""The USM drive's input path ``q(u)``: saturation, dead zone, DAC quantisation.

The three are applied in the order a drive would apply them (spec section 1).
Rounding has a zero derivative almost everywhere, which would cut every
gradient through the drive; the quantiser therefore uses a straight-through
estimator: the value is quantised, the derivative is the identity.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

from .._pytree import pytree
from ..validation import check_range


def quantize(y: Array, step: Array) -> Array:
    """Round ``y`` to a multiple of ``step`` (``step = 0``: no quantisation).

    Straight-through: the value is quantised, the gradient is that of ``y``.
    """
    on = step > 0
    q = jnp.where(on, step, 1.0)
    rounded = jnp.where(on, jnp.round(y / q) * q, y)
    return y + jax.lax.stop_gradient(rounded - y)


@pytree
class Drive:
    """Drive nonlinearities.

    Attributes:
      u_max: saturation, V.
      u_dz: dead zone half-width, V (output 0 for ``|u| < u_dz``, shifted beyond).
      dac_step: DAC resolution, V (16 bit over +-10 V by default; 0 turns it off).
    """

    u_max: Array = 10.0  # V
    u_dz: Array = 0.3  # V
    dac_step: Array = 20.0 / 2**16  # V

    def __post_init__(self):
        check_range("Drive", "u_max", self.u_max, 0.0, lo_open=True)
        check_range("Drive", "u_dz", self.u_dz, 0.0)
        check_range("Drive", "dac_step", self.dac_step, 0.0, 1.0)


def drive_output(u: Array, d: Drive) -> Array:
    """``q(u)``, V: what reaches the motor for a commanded voltage ``u``."""
    sat = jnp.clip(u, -d.u_max, d.u_max)
    dz = jnp.sign(sat) * jnp.maximum(jnp.abs(sat) - d.u_dz, 0.0)
    return quantize(dz, d.dac_step)
