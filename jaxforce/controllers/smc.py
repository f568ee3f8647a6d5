"""Adaptive PI-type sliding-mode compensator with projection (paper eqs. 25, 28, 29).

``u_s = rho_hat sign(s)``, ``s = e^T P B``, ``rho_hat' = Proj(rho_hat, rho |s|)``.
The projection of eq. 29 for a scalar gain reduces to
``phi`` when ``l <= 0`` or ``l' phi <= 0`` and ``(1 - l) phi`` otherwise, with
``l = (rho_hat^2 - Theta^2) / (v^2 + 2 v Theta)``; it keeps ``rho_hat <= Theta + v``.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from jax import Array

from .._pytree import pytree
from ..validation import check_range


@pytree
class SMCParams:
    """SMC parameters.

    Attributes:
      rho: adaptation rate of eq. 28 (V / (s * unit of s)); of order 1e3-1e5.
      rho0: initial gain ``rho_hat(0)``, V.
      theta: bound ``Theta_rho`` on ``rho_hat``, V.
      v_proj: projection margin ``v`` of eq. 29, V.
      boundary: boundary-layer width in units of ``s`` (0: exact sign, the
        default; > 0: ``tanh(s / boundary)``, for gradients).
    """

    rho: Array = 2e3
    rho0: Array = 0.0  # V
    theta: Array = 0.1  # V
    v_proj: Array = 0.02  # V
    boundary: Array = 0.0

    def __post_init__(self):
        check_range("SMCParams", "rho", self.rho, 0.0)
        check_range("SMCParams", "rho0", self.rho0, 0.0)
        check_range("SMCParams", "theta", self.theta, 0.0, lo_open=True)
        check_range("SMCParams", "v_proj", self.v_proj, 0.0, lo_open=True)
        check_range("SMCParams", "boundary", self.boundary, 0.0)


def smooth_sign(s: Array, width: Array) -> Array:
    """``sign(s)`` for ``width == 0``, else ``tanh(s / width)`` (double-where safe)."""
    on = width > 0
    w = jnp.where(on, width, 1.0)
    return jnp.where(on, jnp.tanh(s / w), jnp.sign(s))


def projection(rho_hat: Array, phi: Array, theta: Array, v: Array) -> Array:
    """Projection operator of eq. 29 for a scalar parameter."""
    denom = v**2 + 2.0 * v * theta
    l = (rho_hat**2 - theta**2) / denom
    dl = 2.0 * rho_hat / denom
    free = (l <= 0.0) | (dl * phi <= 0.0)
    return jnp.where(free, phi, (1.0 - l) * phi)


def smc_step(p: SMCParams, rho_hat: Array, s: Array, Ts: float) -> tuple[Array, Array]:
    """``(u_s, rho_hat_next)``: eq. 25 with the current gain, then one Euler step of eq. 28."""
    u_s = rho_hat * smooth_sign(s, p.boundary)
    rho_next = rho_hat + Ts * projection(rho_hat, p.rho * jnp.abs(s), p.theta, p.v_proj)
    # The continuous projection keeps rho_hat in [0, Theta + v]; the clip keeps the
    # Euler-discretised law there too.
    return u_s, jnp.clip(rho_next, 0.0, p.theta + p.v_proj)


@dataclasses.dataclass(frozen=True)
class SMC:
    """The ``u_s`` piece (eqs. 25, 28, 29): reads ``params.smc``; its state is the adaptive gain ``rho_hat``, V."""

    name: str = "smc"
    needs_s = True

    def check(self, p) -> None:
        """No static condition beyond the field ranges checked when ``SMCParams`` is built."""

    def init(self, p):
        return jnp.asarray(p.smc.rho0, dtype=jnp.result_type(p.b_hat, float))

    def step(self, p, rho_hat, ctx, Ts: float):
        u_s, rho_next = smc_step(p.smc, rho_hat, ctx.s, Ts)
        return u_s, rho_next, ctx, {"u_s": u_s, "rho_hat": rho_hat}
