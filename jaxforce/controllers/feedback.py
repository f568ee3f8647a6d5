"""Feedforward plus PID-type feedback ``u_F`` (paper eq. 13) and its error model (eq. 23)."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from .._pytree import pytree
from ..validation import check_range
from .signals import Signals


@pytree
class FeedbackGains:
    """Gains of ``u_F = b_hat^-1 (F_d + mu e + alpha e' + beta int e)`` (eq. 13).

    Property 1 needs ``s^2 + k_mu s + k_beta`` Hurwitz with ``k_mu = (1 + mu)/alpha``
    and ``k_beta = beta/alpha``; with ``alpha > 0`` that is ``mu > -1`` and
    ``beta > 0`` (checked by :func:`jaxforce.analysis.stability.hurwitz`, not here, so that
    a user may still simulate unstable gains on purpose).

    Attributes:
      mu: proportional gain, dimensionless.
      alpha: derivative gain, s.
      beta: integral gain, 1/s.
    """

    mu: Array = 10.0  # -
    alpha: Array = 0.01  # s
    beta: Array = 1000.0  # 1/s

    def __post_init__(self):
        check_range("FeedbackGains", "mu", self.mu, -1e6, 1e6)
        check_range("FeedbackGains", "alpha", self.alpha, 0.0, 10.0, lo_open=True)
        check_range("FeedbackGains", "beta", self.beta, -1e9, 1e9)


def u_feedback(g: FeedbackGains, b_hat: Array, sig: Signals) -> Array:
    """``u_F``, V (eq. 13)."""
    return (sig.F_d + g.mu * sig.e + g.alpha * sig.de + g.beta * sig.ie) / b_hat


def error_model(g: FeedbackGains, b_hat: Array) -> tuple[Array, Array]:
    """``A`` (2x2) and ``B`` (2,) of ``e' = A e + B eps``, ``e = [e_F, int e_F]`` (eq. 23)."""
    k_mu = (1.0 + g.mu) / g.alpha
    k_beta = g.beta / g.alpha
    one = jnp.ones_like(k_mu)
    A = jnp.array([[-k_mu, -k_beta], [one, 0.0 * one]])
    B = jnp.array([b_hat / g.alpha, 0.0 * one])
    return A, B
