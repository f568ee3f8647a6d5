"""Force sensor (with optional amplifier lag) and linear encoder (spec section 3)."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from .._pytree import pytree, static_field
from .drive import quantize
from ..validation import check_range


@pytree
class Sensors:
    """Sensor parameters.

    Attributes:
      force_noise: standard deviation of white Gaussian force noise, N.
      encoder_res: encoder resolution, m (0: exact position).
      amp_cutoff: force amplifier first-order low-pass cutoff, Hz (used when
        ``amp_filter`` is on).
      amp_filter: whether the amplifier low-pass is modelled (structure).
    """

    force_noise: Array = 5e-4  # N
    encoder_res: Array = 1e-7  # m
    amp_cutoff: Array = 100.0  # Hz
    amp_filter: bool = static_field(False)

    def __post_init__(self):
        check_range("Sensors", "force_noise", self.force_noise, 0.0, 1.0)
        check_range("Sensors", "encoder_res", self.encoder_res, 0.0, 1e-3)
        check_range("Sensors", "amp_cutoff", self.amp_cutoff, 0.0, lo_open=True)


def amplifier_update(F_amp: Array, F: Array, h: Array, s: Sensors) -> Array:
    """Advance the amplifier output over ``h`` s towards the true force ``F`` (exact first-order step)."""
    if not s.amp_filter:
        return F
    a = 1.0 - jnp.exp(-2.0 * jnp.pi * s.amp_cutoff * h)
    return F_amp + a * (F - F_amp)


def measure_force(F_amp: Array, noise: Array, s: Sensors) -> Array:
    """Measured force, N: amplifier output plus ``force_noise * noise`` (``noise`` ~ N(0, 1))."""
    return F_amp + s.force_noise * noise


def measure_position(x: Array, s: Sensors) -> Array:
    """Encoder reading, m: ``x`` quantised to ``encoder_res``."""
    return quantize(x, s.encoder_res)
