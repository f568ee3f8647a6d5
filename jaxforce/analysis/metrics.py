"""Tracking and effort metrics (spec section 4), from the simulator's running sums.

All errors are ``F_d - F`` with the *true* force, over the whole run (up to a
divergence, after which nothing is counted). Effort sums cover the first
``SimOptions.effort_window`` seconds (5 s, as in the paper):
``sum |u_NN|``, ``sum |u_s|`` and the RBFNN share
``sum |u_NN| / (sum |u_NN| + sum |u_s|)`` of the nonlinear part ``u_n = u_s + u_NN``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from ..simulate import Accumulators, SimResult, Trajectory

PAPER_PEAK = 0.2  # N, the reference's maximum, for MaxAE in %


class Metrics(NamedTuple):
    """Per-run metrics (scalars, or arrays under vmap).

    Attributes:
      rmse: root-mean-square force error, N.
      mae: mean absolute force error, N.
      maxae: maximum absolute force error, N.
      maxae_pct: ``maxae`` as % of 0.2 N.
      maxae_t: time of ``maxae``, s (the first step where ``|e|`` reached it; 0 when ``e`` stays 0): where
        in the reference's period a run fails.
      effort_nn: ``sum |u_NN|`` over the effort window, V.
      effort_s: ``sum |u_s|`` over the effort window, V.
      nn_share: ``effort_nn / (effort_nn + effort_s)`` (NaN-free: 0 when both are 0).
      tv_u: total variation of ``u``, V (chattering).
      max_F: maximum true force, N (overshoot checks).
      thm1_fraction: fraction of steps with ``rho_hat >= |u_n* - u_NN|``.
      v_decrease_fraction: of the steps that met that condition, the fraction
        after which ``V_e = e^T P e / 2`` decreased.
      e_trend: least-squares slope of ``||e||`` over time, 1/s units of ``||e||``.
    """

    rmse: Array
    mae: Array
    maxae: Array
    maxae_pct: Array
    maxae_t: Array
    effort_nn: Array
    effort_s: Array
    nn_share: Array
    tv_u: Array
    max_F: Array
    thm1_fraction: Array
    v_decrease_fraction: Array
    e_trend: Array


def _safe_div(a: Array, b: Array) -> Array:
    ok = b > 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def from_accumulators(acc: Accumulators) -> Metrics:
    """Metrics from the running sums of :func:`jaxforce.simulate` (jit/vmap/grad friendly).

    Args:
      acc: the run's :class:`Accumulators` (``SimResult.acc``; any batch shape, as vmapped runs give).

    Returns:
      :class:`Metrics` of the same batch shape: errors in N (RMSE, MAE, MaxAE), MaxAE in % of the fixed
      0.2 N peak, efforts in V summed over the effort window, fractions dimensionless (see the fields).
    """
    n = acc.n
    rmse = jnp.sqrt(_safe_div(acc.sum_e2, n))
    tot = acc.effort_nn + acc.effort_s
    den = n * acc.sum_t2 - acc.sum_t**2
    slope = _safe_div(n * acc.sum_ten - acc.sum_t * acc.sum_en, den)
    return Metrics(
        rmse=rmse,
        mae=_safe_div(acc.sum_abs_e, n),
        maxae=acc.max_abs_e,
        maxae_pct=100.0 * acc.max_abs_e / PAPER_PEAK,
        maxae_t=acc.t_max_e,
        effort_nn=acc.effort_nn,
        effort_s=acc.effort_s,
        nn_share=_safe_div(acc.effort_nn, tot),
        tv_u=acc.tv_u,
        max_F=acc.max_F,
        thm1_fraction=_safe_div(acc.thm_cond, n),
        v_decrease_fraction=_safe_div(acc.thm_decr, acc.thm_pairs),
        e_trend=slope,
    )


def metrics(result: SimResult) -> Metrics:
    """The :class:`Metrics` of a :class:`~jaxforce.simulate.SimResult` (RMSE, MAE, MaxAE in N, effort sums
    in V, shares and Theorem 1 fractions; the fields' docstrings give each unit), computed from the scan's
    accumulators alone, so it works with ``SimOptions(record=False)`` and under ``vmap`` / ``grad``.
    A diverged run's metrics cover the steps before its divergence (see ``SimResult.status``)."""
    return from_accumulators(result.acc)


def error_stats(traj: Trajectory, t_from: float = 0.0, t_to: float = np.inf) -> dict[str, np.ndarray]:
    """RMSE, MAE and MaxAE (N) of a recorded trajectory over ``[t_from, t_to)`` (numpy, for reports)."""
    t = np.asarray(traj.t)
    e = np.asarray(traj.F_d) - np.asarray(traj.F)
    m = (t >= t_from) & (t < t_to)
    e = np.where(m, e, np.nan)
    return {
        "rmse": np.sqrt(np.nanmean(e**2, axis=-1)),
        "mae": np.nanmean(np.abs(e), axis=-1),
        "maxae": np.nanmax(np.abs(e), axis=-1),
    }


def as_dict(m: Metrics) -> dict[str, float | list]:
    """Plain-Python view of :class:`Metrics` (for JSON)."""
    out = {}
    for k, v in m._asdict().items():
        a = np.asarray(v)
        out[k] = a.item() if a.ndim == 0 else a.tolist()
    return out
