"""Hunt-Crossley contact between the tool tip and the membrane (paper eq. 2).

``F = max(0, lambda * xp**nu + gamma * xp**nu * v)`` with ``xp = max(x, 0)``:
no force without contact, and the membrane never pulls.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import Array

from .._xla.fastmath import pow_positive
from .._pytree import pytree
from ..validation import ParameterError, check_range


def safe_pow(x: Array, p: Array) -> Array:
    """``max(x, 0) ** p`` with finite values and gradients at and below zero.

    The "double where": the power is evaluated at a harmless point (1) where
    ``x <= 0``, so neither the value nor the gradient with respect to ``x`` or
    ``p`` (``log(x)``) is ever evaluated at zero.
    """
    pos = x > 0
    xs = jnp.where(pos, x, 1.0)
    return jnp.where(pos, _pow(xs, p), 0.0)


# Exponents with a cheaper exact form than the general ``exp(p log x)`` power.
# They are used only when the exponent is a concrete Python number (structure
# under jit, see :func:`static_exponent`); a traced exponent always takes the
# general power, so gradients in ``nu`` are unaffected.
FAST_EXPONENTS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)


def _pow(x: Array, p) -> Array:
    """``x ** p`` for ``x > 0``, with a sqrt/multiply form for the exponents in ``FAST_EXPONENTS``."""
    if isinstance(p, (int, float)) and not isinstance(p, bool) and float(p) in FAST_EXPONENTS:
        p = float(p)
        whole = int(p)
        out = jnp.sqrt(x) if p != whole else None
        for _ in range(whole):
            out = x if out is None else out * x
        return out
    # exp(p log x) with a vectorisable float64 log (see jaxforce._fastmath): XLA's
    # general power handles cases that cannot occur here (x > 0), and its float64
    # log is a scalar library call. Relative difference ~|p log x| ulp (~1e-15).
    return pow_positive(x, p)


def static_exponent(nu) -> float | None:
    """``nu`` as a Python float if it is concrete and in ``FAST_EXPONENTS``, else ``None``.

    :func:`jaxforce.simulate` uses it to pass the default exponent 1.5 to the
    jitted loop as structure, so that ``x**1.5`` becomes ``x * sqrt(x)``
    (about 3x cheaper than the general power on CPU). Tracers (``nu`` under
    ``jit``, ``vmap`` or ``grad``) return ``None``: the general power is used.
    """
    import jax

    if isinstance(nu, jax.core.Tracer):
        return None
    try:
        arr = np.asarray(nu)
    except Exception:  # pragma: no cover - exotic array types
        return None
    if arr.ndim != 0:
        return None
    val = float(arr)
    return val if val in FAST_EXPONENTS else None


@pytree
class Membrane:
    """Hunt-Crossley membrane parameters (paper eq. 2).

    Attributes:
      lam: stiffness coefficient, N/m^nu.
      gamma: damping coefficient, N s/m^(nu+1).
      nu: exponent, dimensionless.
    """

    lam: Array = 2.0e4  # N/m^nu
    gamma: Array = 6.0e5  # N s/m^(nu+1)
    nu: Array = 1.5  # -

    def __post_init__(self):
        check_range("Membrane", "lam", self.lam, 0.0, lo_open=True)
        check_range("Membrane", "gamma", self.gamma, 0.0)
        # nu <= 1: an infinite (nu < 1) or abrupt contact stiffness nu lam x^(nu-1) at first touch; the
        # sweeps' physical limit (sweep.targets.PHYSICAL_LIMITS), one range for every way a membrane is given
        check_range("Membrane", "nu", self.nu, 1.0, 5.0, lo_open=True)


MEMBRANES: dict[str, Membrane] = {
    "single_layer": Membrane(),
    "two_layer": Membrane(lam=4.0e4, gamma=1.2e6, nu=1.5),
}


def gamma_from_a_hc(a_hc, lam):
    """The damping coefficient ``gamma = 1.5 a_hc lam``, N s/m^(nu+1), of Hunt-Crossley damping factor
    ``a_hc`` s/m and stiffness ``lam`` N/m^nu (docs/model.md, the tissue box); numbers or arrays."""
    return 1.5 * a_hc * lam


def a_hc_from_gamma(gamma, lam):
    """The damping factor ``a_hc``, s/m, of :func:`gamma_from_a_hc`'s ``gamma`` (its inverse)."""
    return gamma / (1.5 * lam)


def membrane(name: str = "single_layer") -> Membrane:
    """A membrane preset: ``single_layer`` (default) or ``two_layer`` (double thickness)."""
    try:
        return MEMBRANES[name]
    except KeyError:
        pathlike = isinstance(name, str) and ("/" in name or name.endswith((".json", ".toml")))
        hint = " (read as a preset: there is no file of that name)" if pathlike else ""
        raise ParameterError(f"membrane preset {name!r} is unknown{hint}; allowed: {sorted(MEMBRANES)} or a "
                             "membrane file (JSON/TOML)") from None


def contact_force(x: Array, v: Array, mem: Membrane) -> Array:
    """Hunt-Crossley force, N (eq. 2), never negative.

    Args:
      x: indentation, m (``x > 0`` is contact).
      v: indentation rate, m/s.
      mem: membrane parameters.
    """
    xn = safe_pow(x, mem.nu)
    return jnp.maximum(0.0, xn * (mem.lam + mem.gamma * v))


def contact_stiffness(x: Array, mem: Membrane) -> Array:
    """``dF/dx`` at rest, N/m: ``nu * lambda * x**(nu-1)`` (eq. 3)."""
    return mem.nu * mem.lam * safe_pow(x, mem.nu - 1.0)


def indentation_for_force(F: Array, mem: Membrane) -> Array:
    """Static indentation, m, that gives force ``F`` N at rest: ``(F/lambda)**(1/nu)``."""
    return safe_pow(F / mem.lam, 1.0 / mem.nu)
