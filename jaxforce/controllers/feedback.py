"""Feedforward plus PID-type feedback ``u_F`` (paper eq. 13), its error model (eq. 23) and Property 1.

The :class:`Feedback` piece of a composed controller (:mod:`.compose`)
computes ``u_F`` and the sliding variable ``s = e^T P B`` that the RBFNN and
SMC pieces use.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._pytree import pytree
from ..validation import ParameterError, check_range
from .lyapunov import solve_lyapunov
from .signals import Signals


@pytree
class FeedbackGains:
    """Gains of ``u_F = b_hat^-1 (F_d + mu e + alpha e' + beta int e)`` (eq. 13).

    Property 1 needs ``s^2 + k_mu s + k_beta`` Hurwitz with ``k_mu = (1 + mu)/alpha``
    and ``k_beta = beta/alpha``; with ``alpha > 0`` that is ``mu > -1`` and
    ``beta > 0`` (checked by :func:`hurwitz` / :meth:`Feedback.check`, not here,
    so that a user may still simulate unstable gains on purpose).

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


def lyapunov_pb(p) -> tuple[Array, Array]:
    """``P`` and ``P B`` for the error model of the gains in ``p`` (a :class:`~.compose.LearningParams`)."""
    A, B = error_model(p.gains, p.b_hat)
    Q = jnp.diag(jnp.asarray(p.q, dtype=A.dtype))
    P = solve_lyapunov(A, Q)
    return P, P @ B


def hurwitz(gains: FeedbackGains):
    """Property 1: is ``s^2 + k_mu s + k_beta`` Hurwitz (both roots in the open left half-plane)?

    With ``k_mu = (1 + mu)/alpha`` and ``k_beta = beta/alpha`` a monic quadratic
    is Hurwitz iff both coefficients are positive. Returns a bool, or a bool
    array for batched gains.
    """
    mu, alpha, beta = (np.asarray(v, dtype=float) for v in (gains.mu, gains.alpha, gains.beta))
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = (alpha > 0) & ((1.0 + mu) / alpha > 0) & (beta / alpha > 0)
    return bool(ok) if ok.ndim == 0 else ok


def check_hurwitz(gains: FeedbackGains) -> None:
    """Raise :class:`ParameterError` unless the gains pass the Hurwitz test.

    Skipped for traced gains (inside ``jit``/``vmap``/``grad``): the check is
    for the concrete values a user passes in.
    """
    leaves = jax.tree_util.tree_leaves(gains)
    if any(isinstance(l, jax.core.Tracer) for l in leaves):
        return
    ok = np.asarray(hurwitz(gains))
    if np.all(ok):
        return
    idx = tuple(int(i) for i in np.argwhere(~ok)[0]) if ok.ndim else ()
    mu, alpha, beta = (float(np.asarray(v, dtype=float)[idx] if np.ndim(v) else v) for v in (gains.mu, gains.alpha, gains.beta))
    where = f" (batch element {idx})" if idx else ""
    raise ParameterError(
        f"gains mu={mu:g}, alpha={alpha:g}, beta={beta:g}{where} fail the Hurwitz test of Property 1 "
        f"(need alpha > 0, mu > -1, beta > 0: k_mu = (1+mu)/alpha = {(1 + mu) / alpha:g}, "
        f"k_beta = beta/alpha = {beta / alpha:g}); pass allow_unstable=True (jaxforce simulate and export: "
        "--allow-unstable) to use them anyway"
    )


class FeedbackState(NamedTuple):
    """``P`` (2, 2) solving ``A^T P + P A = -Q`` and ``P B`` (2,): constant, derived from the gains."""

    P: Array
    PB: Array


@dataclasses.dataclass(frozen=True)
class Feedback:
    """The ``u_F`` piece (eq. 13); provides ``s = e^T P B`` (eq. 25), ``V = e^T P e / 2`` and ``||e||``."""

    name: str = "feedback"
    provides_s = True
    linear = True  # u_F is linear in the state (the certificate solves its loop's equilibrium)

    def check(self, p) -> None:
        check_hurwitz(p.gains)

    def init(self, p) -> FeedbackState:
        return FeedbackState(*lyapunov_pb(p))

    def step(self, p, st: FeedbackState, ctx, Ts: float):
        s = ctx.e @ st.PB
        u_F = u_feedback(p.gains, p.b_hat, ctx.sig)
        aux = {"u_F": u_F, "s": s, "V": 0.5 * ctx.e @ st.P @ ctx.e, "e_norm": jnp.sqrt(jnp.sum(jnp.square(ctx.e)))}
        return u_F, st, ctx._replace(s=s), aux


__all__ = ["Feedback", "FeedbackGains", "FeedbackState", "ParameterError", "check_hurwitz", "error_model", "hurwitz",
           "lyapunov_pb", "u_feedback"]
