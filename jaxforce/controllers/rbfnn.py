"""RBF neural network ``u_NN = w^T phi(chi)`` with the Lyapunov learning law (eqs. 14-18, 24).

``chi = (x, x', F')`` from the measured signals, divided by ``scale`` so that
each component is of order one; centres and widths live in that normalised
space. ``phi_0 = 1`` is the threshold term (eq. 16).
"""

from __future__ import annotations

import dataclasses
import itertools

import jax.numpy as jnp
import numpy as np
from jax import Array

from .._pytree import pytree
from ..validation import ParameterError, check_range


def grid_centres(per_axis: tuple[int, ...] = (3, 3, 3), lo=(0.0, -1.0, -1.0), hi=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Centres on a regular grid in normalised ``chi`` space, shape ``(prod(per_axis), 3)``."""
    axes = [np.linspace(a, b, n) if n > 1 else np.array([(a + b) / 2]) for n, a, b in zip(per_axis, lo, hi)]
    return np.array(list(itertools.product(*axes)), dtype=float)


_DEFAULT_CENTRES = grid_centres()


@pytree
class RBFParams:
    """RBFNN parameters.

    Attributes:
      centres: ``(n, 3)`` centres ``mu_i`` in normalised chi space (eq. 17).
      widths: ``(n,)`` widths ``sigma_i`` in normalised units (eq. 17), > 0.
      scale: ``(3,)`` normalisation of ``chi = (x [m], x' [m/s], F' [N/s])``.
      kappa: learning rate of eq. 24 (units: V / (s * unit of s)); large (default 2e4)
        because ``s = e^T P B`` is small (of order 1e-5 to 1e-3).
      w_max: bound on each weight, V (a safeguard for long runs; default 5 V).
    """

    centres: Array = dataclasses.field(default_factory=lambda: _DEFAULT_CENTRES.copy())
    widths: Array = dataclasses.field(default_factory=lambda: np.ones(len(_DEFAULT_CENTRES)))
    scale: Array = dataclasses.field(default_factory=lambda: np.array([5e-4, 2e-3, 1.0]))
    kappa: Array = 2e4
    w_max: Array = 5.0

    def __post_init__(self):
        c = np.shape(self.centres)
        if len(c) == 2 and (c[1] != 3 or np.shape(self.widths)[-1:] != c[:1]):
            raise ParameterError(
                f"RBFParams: centres must have shape (n, 3) and widths (n,); got {c} and {np.shape(self.widths)}"
            )
        check_range("RBFParams", "widths", self.widths, 0.0, lo_open=True)
        check_range("RBFParams", "scale", self.scale, 0.0, lo_open=True)
        check_range("RBFParams", "kappa", self.kappa, 0.0)
        check_range("RBFParams", "w_max", self.w_max, 0.0, lo_open=True)

    @property
    def n_weights(self) -> int:
        return int(np.shape(self.centres)[-2]) + 1


def features(p: RBFParams, chi: Array) -> Array:
    """``phi(chi) = [1, exp(-||chi/scale - mu_i||^2 / sigma_i^2)]``, shape ``(n + 1,)`` (eqs. 16-17)."""
    z = chi / p.scale
    # ||z - mu_i||^2 as a chain over the 3 coordinates with the centres read one coordinate at a time
    # (rows of the (3, n) transpose): batched, the (N, n) kernel then reads them contiguously, where
    # columns of the (n, 3) array are stride-3 loads that XLA:CPU does not vectorise (1.6x slower).
    ct = jnp.swapaxes(jnp.asarray(p.centres), -1, -2)
    d2 = jnp.square(z[..., 0, None] - ct[..., 0, :])
    for j in range(1, ct.shape[-2]):
        d2 = d2 + jnp.square(z[..., j, None] - ct[..., j, :])
    phi = jnp.exp(-d2 / jnp.square(p.widths))
    return jnp.concatenate([jnp.ones_like(phi[:1]), phi])


def learn(p: RBFParams, w: Array, phi: Array, s: Array, Ts: float) -> Array:
    """One Euler step of the learning law ``w' = kappa s phi`` (eq. 24, estimate form), clipped to ``w_max``."""
    return jnp.clip(w + Ts * p.kappa * s * phi, -p.w_max, p.w_max)


def step(p: RBFParams, w: Array, chi: Array, s: Array, Ts: float) -> tuple[Array, Array]:
    """``u_NN = w . phi(chi)`` (eq. 18) and the learning step of eq. 24: ``(u_NN, w_new)``, V."""
    phi = features(p, chi)
    return jnp.sum(w * phi, axis=-1), learn(p, w, phi, s, Ts)


@dataclasses.dataclass(frozen=True)
class RBFNN:
    """The ``u_NN`` piece (eqs. 18, 24): reads ``params.rbf``; its state is the weight vector ``w`` ``(n + 1,)``, V.

    ``chi = (x, x', F')`` comes from the encoder and the filtered force
    derivative of the shared front-end; ``s`` from the feedback piece.
    """

    name: str = "rbfnn"
    needs_s = True

    def check(self, p) -> None:
        c = np.shape(p.rbf.centres)
        if len(c) != 2 or c[1] != 3:
            raise ParameterError(f"RBFParams.centres must have shape (n, 3); got {c}")

    def init(self, p) -> Array:
        return jnp.zeros((p.rbf.n_weights,), dtype=jnp.result_type(p.b_hat, float))

    def step(self, p, w: Array, ctx, Ts: float):
        sig = ctx.sig
        u_NN, w_new = step(p.rbf, w, jnp.stack([sig.x, sig.dx, sig.dF]), ctx.s, Ts)
        return u_NN, w_new, ctx, {"u_NN": u_NN, "w_norm": jnp.sqrt(jnp.sum(jnp.square(w)))}
