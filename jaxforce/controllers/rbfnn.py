"""RBF neural network ``u_NN = w^T phi(chi)`` with the Lyapunov learning law (eqs. 14-18, 24).

``chi = (x, x', F')`` from the measured signals, divided by ``scale`` so that
each component is of order one; centres and widths live in that normalised
space. ``phi_0 = 1`` is the threshold term (eq. 16).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .._pytree import pytree
from .._xla.layout import dot_stored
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
      kappa: learning rate of eq. 24 (units: V / (s * unit of s)); of order
        1e5-1e6 because ``s = e^T P B`` is of order 1e-5.
      w_max: bound on each weight, V (a safeguard for long runs; large default).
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


def _step_plain(Ts: float, p: RBFParams, w: Array, chi: Array, s: Array) -> tuple[Array, Array]:
    phi = features(p, chi)
    return dot_stored(w, phi), learn(p, w, phi, s, Ts)


def _runs_last(x: Array, batched: bool) -> Array:
    """A batched array with its run axis (0) moved last; an unbatched one with a trailing axis of 1."""
    x = jnp.asarray(x)
    return jnp.moveaxis(x, 0, -1) if batched else x[..., None]


def _features_runs_last(p: RBFParams, bp, chi: Array, runs: int) -> Array:
    """:func:`features` of ``runs`` runs at once: ``chi`` ``(3, runs)``, result ``(n + 1, runs)``;
    ``bp``: which fields of ``p`` are batched (their run axis first)."""
    L = _runs_last
    z = chi / L(p.scale, bp.scale)
    ct = jnp.swapaxes(L(p.centres, bp.centres), 0, 1)  # (3, n, runs or 1)
    d2 = jnp.square(z[0, None] - ct[0])
    for j in range(1, ct.shape[0]):
        d2 = d2 + jnp.square(z[j, None] - ct[j])
    phi = jnp.broadcast_to(jnp.exp(-d2 / jnp.square(L(p.widths, bp.widths))), (ct.shape[1], runs))
    return jnp.concatenate([jnp.ones_like(phi[:1]), phi])


def _step_runs_last(Ts: float, axis_size: int, in_batched, p: RBFParams, w: Array, chi: Array, s: Array):
    """The batched :func:`step`: the same arithmetic on ``(n + 1, runs)`` arrays (runs on the minor axis)."""
    bp, bw, bchi, bs = in_batched
    L = _runs_last
    phi = _features_runs_last(p, bp, L(chi, bchi), axis_size)
    wl = jnp.broadcast_to(L(w, bw), phi.shape)
    u = jnp.sum(wl * phi, axis=0)
    w_max = L(p.w_max, bp.w_max)
    w_new = jnp.clip(wl + Ts * L(p.kappa, bp.kappa) * L(s, bs) * phi, -w_max, w_max)
    return (u, jnp.moveaxis(w_new, -1, 0)), (True, True)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _step(Ts: float, p: RBFParams, w: Array, chi: Array, s: Array) -> tuple[Array, Array]:
    fast = jax.custom_batching.custom_vmap(functools.partial(_step_plain, Ts))
    fast.def_vmap(functools.partial(_step_runs_last, Ts))
    return fast(p, w, chi, s)


@_step.defjvp
def _step_jvp(Ts, primals, tangents):
    # Derivatives (and their batching) go through the plain formulation.
    return jax.jvp(functools.partial(_step_plain, Ts), primals, tangents)


def step(p: RBFParams, w: Array, chi: Array, s: Array, Ts: float) -> tuple[Array, Array]:
    """``u_NN = w . phi(chi)`` (eq. 18) and the learning step of eq. 24: ``(u_NN, w_new)``.

    One run: :func:`features`, :func:`jaxforce._xla.layout.dot_stored` and
    :func:`learn`. Under ``jax.vmap`` a batching rule
    (``jax.custom_batching.custom_vmap``) does the same arithmetic with the
    runs on the *minor* axis, ``(n + 1, runs)``: vmap's own rule puts them
    first, ``(runs, n + 1)``, where XLA:CPU vectorises the 28-long rows with
    a remainder and reads the weights as stride-28 columns for the sum.
    The weights are transposed in and out; in a small batch the simulation
    asks XLA to store its carried ``(runs, n + 1)`` weights runs-minor too
    (:func:`jaxforce._xla.layout.runs_minor`), so that those transposes are
    contiguous reads; in a larger one XLA keeps them row-major and fuses the
    transposes into the kernels that read them.
    Same results bit for bit; 1.04-1.10x per batched run-step in a sweep
    group (docs/performance.md, item 14). Derivatives (``jvp``, ``grad``,
    also batched) use the plain formulation through a custom JVP, so
    gradients are unchanged.
    """
    p = jax.tree_util.tree_map(jnp.asarray, p)
    return _step(Ts, p, w, chi, s)
