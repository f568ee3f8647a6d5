"""Gradient estimators of the tuning objective, selected by ``[optimizer] estimator``.

Every estimator returns an estimate of the gradient in ``z`` of the batch objective
``L(z) = aggregate_i l_i(z)`` (``l_i`` the per-scenario loss after the transform), or of its
Gaussian-smoothed version ``L_sigma(z) = aggregate_i E_eps[l_i(z + sigma eps)]``:

* ``pathwise``: ``jax.grad`` (or forward mode) of ``L`` itself: exact, but through a chattering,
  contact-losing or limit-cycling loop locally exact and globally misleading (docs/tuning.md).
  With the legacy ``smoothing_start/end`` > 0 each scenario runs at one Gaussian offset.
* ``smoothing``: randomised smoothing with ``K = samples`` offsets per scenario: the mean of the
  pathwise gradients at ``z + sigma eps_ik`` (first-order estimate of ``grad L_sigma``).
* ``zero_order``: ``K`` antithetic Gaussian pairs per scenario,
  ``(l_i(z + sigma eps) - l_i(z - sigma eps)) / (2 sigma) eps``: forward runs only.
* ``alpha_order``: the alpha-order estimator of Suh, Simchowitz, Zhang and Tedrake (ICML 2022, "Do
  differentiable simulators give better policy gradients?"). Per scenario, the first-order estimate
  ``g1`` (pathwise gradients at both points of each antithetic pair, averaged per pair) and the
  zero-order one ``g0`` (from the same runs' values) are blended as
  ``alpha g1 + (1 - alpha) g0`` with ``alpha = V0 / (V0 + V1)``, ``V`` the empirical variance of each
  mean (trace of the sample covariance over the ``K`` pairs, divided by ``K``): the minimum-variance
  blend of two unbiased estimates. Robustness check (their Sec. 4.3): the blend moves the estimate
  ``alpha |g1 - g0|`` away from the unbiased zero-order one; when that exceeds the confidence
  interval, the first-order estimate is taken to be
  biased (a discontinuity or stiff contact between the samples) and ``alpha = 0``. Here the
  threshold is ``alpha_conf`` standard errors of the difference, ``alpha_conf sqrt(V0 + V1)``, and the
  per-scenario variances (from only 2-4 pairs) are shrunk toward the batch mean (:data:`SHRINK_PAIRS`):
  with raw 2-pair variances the blend was biased by 4 standard errors on a smooth quadratic
  (the weights then correlate with the estimates), with the shrinkage and ``alpha_conf = 3`` by < 2.5.
* ``trimmed``: ``smoothing``'s per-scenario estimates, with the scenarios whose gradient norm
  exceeds ``trim_factor`` x the batch median left out of the step (their weight is spread over the
  others; the loss still counts them): variance control against the few oscillating loops whose
  pathwise derivative is 1e2-1e4 x the others' and of the wrong sign.
* ``windowed``: truncated gradients over short horizons from warm-started states (multiple shooting).
  A forward run at the current ``z`` (no derivative) gives the closed-loop states (plant, amplifier,
  controller, delay line, detectors; :class:`jaxforce.LoopState`) at the starts of ``K = windows``
  equal windows of ``W = n_steps / K`` steps; the loss is then differentiated over the K windows, each
  simulated from its saved start (``stop_gradient``), batched with ``vmap``
  (:meth:`tuning.objective.Objective.one_windowed`). The window sums are merged as the whole run's:
  ``RMSE = sqrt(sum_j S_j / sum_j n_j)`` from each window's sum of squared errors ``S_j`` over ``n_j``
  steps, MaxAE and max F the max of the windows' maxima, so the *value* is the full objective's (to
  rounding). The *gradient* is that of ``J(merge_j acc_j(z; s_j))`` with the window starts ``s_j`` held
  fixed: it keeps each window's own sensitivity (including through the controller's adaptive states
  inside the window) and drops every cross-window term ``d J / d s_j . d s_j / d z`` — biased, by exactly
  the long-horizon chain ``prod_k d x_{k+1} / d x_k`` that explodes in a chattering or limit-cycling
  loop (Metz et al. 2021, "Gradients are not all you need"; truncated backpropagation through time).
  The bias is small when the loop forgets its state within a window (stable, well-damped windows) and
  large when it does not (slow adaptation, a drift that builds over the horizon). The controller
  constants that ``controller.init`` derives from the parameters (the feedback's Lyapunov ``P``, ``PB``)
  keep their derivative in every window (value saved, derivative of ``init``), so ``K = 1`` is
  ``pathwise``. Deterministic (no offsets unless ``smoothing_start/end`` are set: then one per
  scenario, as ``pathwise``).

Cost in simulations (scenario runs) per scenario and step: :func:`runs_per_scenario`; the cost in
forward-run equivalents is measured by ``python -m tuning.compare`` (one step's time over one forward
batch's).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxforce import ParameterError
from jaxforce.batch import vmap_runs

from .config import CONCRETE_ESTIMATORS, DETERMINISTIC, ESTIMATORS, OptimizerConfig
from .objective import Objective, Scenarios, _shift, smoothing_offsets, value_and_grad

PER_SCENARIO = ("alpha_order", "zero_order", "trimmed")


def runs_per_scenario(cfg: OptimizerConfig) -> int:
    """Scenario runs one gradient estimate costs per scenario (the guard's: :func:`guard_runs_per_scenario`)."""
    if known_estimator(cfg) == "pathwise":
        return 1
    if cfg.estimator == "windowed":  # the warm-start run ((K-1)/K of a run, counted as 1) + K windows (1 run)
        return 1 if int(cfg.windows) == 1 else 2
    if cfg.estimator in ("smoothing", "trimmed"):
        return int(cfg.samples)
    return 2 * int(cfg.samples)  # antithetic pairs


def guard_runs_per_scenario(cfg: OptimizerConfig) -> int:
    """Scenario runs of the guard's re-evaluation per scenario (:func:`candidate_loss`): the estimator's
    forward runs (the same offsets), one for ``pathwise`` and ``windowed`` (the full objective)."""
    return 1 if cfg.estimator in DETERMINISTIC else runs_per_scenario(cfg)


def offsets(cfg: OptimizerConfig, key, z: dict, n: int, sigma: float) -> dict | None:
    """The Gaussian offsets of one step: ``None`` (plain pathwise), ``(n, ...)`` (legacy one-sample
    smoothing of ``pathwise``) or ``(n, K, ...)`` for the sampling estimators. The draws for ``K = 1``
    are those of the legacy smoothing (the same key and shapes)."""
    if not cfg.smooth:
        return None
    if cfg.estimator in DETERMINISTIC:
        return smoothing_offsets(key, z, n, sigma)
    K = int(cfg.samples)
    flat = smoothing_offsets(key, z, n * K, sigma)
    return {k: v.reshape((n, K) + v.shape[1:]) for k, v in flat.items()}


def _repeat(sc: Scenarios, K: int) -> Scenarios:
    return jax.tree_util.tree_map(lambda a: jnp.repeat(jnp.asarray(a), K, axis=0), sc)


def _flat(dz: dict) -> dict:
    return {k: v.reshape((-1,) + v.shape[2:]) for k, v in dz.items()}


def _neg(dz: dict) -> dict:
    return {k: -v for k, v in dz.items()}


def _runs_values(obj: Objective, z: dict, sc: Scenarios, boundary, dz: dict):
    """Per-run loss ``l(z + dz_r)`` over ``n K`` flattened runs, shape ``(n, K)``, and the metrics."""
    n, K = sc.size, next(iter(dz.values())).shape[1]

    def one(d, s):
        per = obj.one(obj.params_at(_shift(z, d), boundary), s)
        return obj.scenario_loss(per.J), per

    f, per = vmap_runs(one)(_flat(dz), _repeat(sc, K))
    return f.reshape(n, K), per


def _runs_grads(obj: Objective, z: dict, sc: Scenarios, boundary, dz: dict, forward: bool):
    """Per-run loss and pathwise gradient in ``z`` at ``z + dz_r``: ``(n, K)``, leaves ``(n, K, ...)``."""
    n, K = sc.size, next(iter(dz.values())).shape[1]

    def one(d, s):
        def f(zz):
            per = obj.one(obj.params_at(_shift(zz, d), boundary), s)
            return obj.scenario_loss(per.J), per

        return value_and_grad(f, forward)(z)

    (f, per), g = vmap_runs(one)(_flat(dz), _repeat(sc, K))
    return f.reshape(n, K), per, {k: v.reshape((n, K) + v.shape[1:]) for k, v in g.items()}


def _sq_norm(tree: dict, lead: int) -> Any:
    """Squared norm of each of the leading ``lead`` axes' entries of a dict of arrays."""
    return sum(jnp.sum(jnp.square(v).reshape(v.shape[:lead] + (-1,)), axis=-1) for v in tree.values())


def _combine(obj: Objective, F, G: dict, clip, keep=None):
    """``sum_i w_i G_i`` with ``w = d aggregate / d F``; optional per-scenario clip and a keep mask."""
    loss, w = jax.value_and_grad(obj.aggregate)(F)
    norms = jnp.sqrt(_sq_norm(G, 1))
    safe = jnp.where(norms > 0, norms, 1.0)
    scale = jnp.where((clip > 0) & (norms > clip), clip / safe, 1.0)
    w = w * scale
    if keep is not None:
        wk = w * keep
        w = wk * (jnp.sum(w) / jnp.where(jnp.sum(wk) != 0, jnp.sum(wk), 1.0))
    return loss, {k: jnp.tensordot(w, v, axes=1) for k, v in G.items()}


# Per-scenario variances from K = 2-4 pairs are too noisy to weigh with (a variance estimated near 0
# makes alpha 0 or 1 by chance); they are shrunk toward the batch mean with the weight of this many pairs.
SHRINK_PAIRS = 4


def _shrink(V, K: int):
    w = (K - 1) / (K - 1 + SHRINK_PAIRS)
    return w * V + (1 - w) * jnp.mean(V)


def _has_barrier(obj: Objective) -> bool:
    return getattr(getattr(obj, "cfg", None), "w_radius", 0.0) > 0 and hasattr(obj, "barrier")


def _plus_barrier(obj: Objective, z: dict, sc: Scenarios, boundary, forward: bool, loss, g: dict):
    """``(loss, g)`` plus the certificate barrier's value and ``z``-gradient at ``z`` itself (not shifted,
    not clipped), as :meth:`tuning.objective.Objective.loss` adds it, for the estimates built from the
    per-scenario runs; unchanged when the objective has no barrier."""
    if not _has_barrier(obj):
        return loss, g
    (v, _), gb = value_and_grad(lambda y: (obj.barrier(obj.params_at(y, boundary), sc), None), forward)(z)
    return loss + v, {k: a + gb[k] for k, a in g.items()}


def _windowed(cfg: OptimizerConfig, obj: Objective, z: dict, sc: Scenarios, boundary, dz: dict | None, forward: bool):
    """Per-scenario loss, metrics and windowed gradient (leaves ``(n, ...)``): see the module docstring."""
    K = int(cfg.windows)

    def one(s, d):
        zd = _shift(z, d)
        # the warm-start run: states at the window starts at the current point, with no derivative
        starts = jax.lax.stop_gradient(obj.window_starts(jax.lax.stop_gradient(obj.params_at(zd, boundary)), s, K))

        def f(zz):
            per = obj.one_windowed(obj.params_at(_shift(zz, d), boundary), s, starts)
            return obj.scenario_loss(per.J), per

        return value_and_grad(f, forward)(z)

    (f, per), g = vmap_runs(one)(sc, dz)  # scenarios first: dz may be None
    return f, per, g


def known_estimator(cfg: OptimizerConfig) -> str:
    """``cfg.estimator`` if it is one of the concrete :data:`tuning.config.ESTIMATORS`, else ParameterError
    (no fall-through; ``auto`` resolves to one of them first, :func:`tuning.auto.resolve`)."""
    if cfg.estimator == "auto":
        raise ParameterError("optimizer.estimator = 'auto' must be resolved first (tuning.auto.resolve); "
                             f"allowed here: {list(CONCRETE_ESTIMATORS)}")
    if cfg.estimator not in CONCRETE_ESTIMATORS:
        raise ParameterError(f"optimizer.estimator = {cfg.estimator!r} is not a known gradient estimator; "
                             f"allowed: {list(ESTIMATORS)}")
    return cfg.estimator


def estimate(cfg: OptimizerConfig, obj: Objective, z: dict, sc: Scenarios, boundary, dz: dict | None, sigma,
             forward: bool) -> tuple[Any, Any, dict, dict]:
    """``(batch loss, per-run metrics, gradient estimate, info)`` of estimator ``cfg.estimator`` at ``z``.

    The batch loss is the aggregate of each scenario's mean over its runs (the estimate of the smoothed
    objective). ``info`` holds diagnostics (``alpha_order``: mean first-order weight, fallback fraction;
    ``trimmed``: fraction of scenarios left out), each a scalar array (0 where not applicable).
    """
    e, clip = known_estimator(cfg), cfg.scenario_clip
    zero = jnp.zeros((), jnp.result_type(float))
    info = {"alpha": zero, "fallback": zero, "trimmed": zero}

    def done(loss, per, g):  # an estimate built from the per-scenario runs: add the barrier, as Objective.loss does
        loss, g = _plus_barrier(obj, z, sc, boundary, forward, loss, g)
        return loss, per, g, info

    if e == "windowed":
        f, per, G = _windowed(cfg, obj, z, sc, boundary, dz, forward)
        loss, gg = _combine(obj, f, G, clip)
        return done(loss, per, gg)
    if e == "pathwise" or (e == "smoothing" and clip <= 0):
        if clip > 0:
            loss, per, g = obj.loss_and_grad(z, sc, boundary, clip, dz, forward)
            return loss, per, g, info
        if e == "pathwise":
            (loss, per), g = value_and_grad(lambda z_: obj.loss(z_, sc, boundary, dz), forward)(z)
            return loss, per, g, info

        def smoothed(z_):
            f, per = _runs_values(obj, z_, sc, boundary, dz)
            return obj.aggregate(jnp.mean(f, axis=1)), per

        (loss, per), g = value_and_grad(smoothed, forward)(z)
        return done(loss, per, g)
    if e in ("smoothing", "trimmed"):
        f, per, g = _runs_grads(obj, z, sc, boundary, dz, forward)
        F = jnp.mean(f, axis=1)
        G = {k: jnp.mean(v, axis=1) for k, v in g.items()}
        keep = None
        if e == "trimmed":
            norms = jnp.sqrt(_sq_norm(G, 1))
            keep = (norms <= cfg.trim_factor * jnp.median(norms)).astype(F.dtype)
            info["trimmed"] = 1.0 - jnp.mean(keep)
        loss, gg = _combine(obj, F, G, clip, keep)
        return done(loss, per, gg)
    K = next(iter(dz.values())).shape[1]
    sig2 = jnp.square(sigma)
    if e == "zero_order":
        fp, per = _runs_values(obj, z, sc, boundary, dz)
        fm, _ = _runs_values(obj, z, sc, boundary, _neg(dz))
        q = {k: ((fp - fm) / (2 * sig2)).reshape(fp.shape + (1,) * (v.ndim - 2)) * v for k, v in dz.items()}
        G = {k: jnp.mean(v, axis=1) for k, v in q.items()}
        loss, gg = _combine(obj, 0.5 * jnp.mean(fp + fm, axis=1), G, clip)
        return done(loss, per, gg)
    # alpha_order
    fp, per, gp = _runs_grads(obj, z, sc, boundary, dz, forward)
    fm, _, gm = _runs_grads(obj, z, sc, boundary, _neg(dz), forward)
    p = {k: 0.5 * (gp[k] + gm[k]) for k in gp}  # first order, one sample per pair
    q = {k: ((fp - fm) / (2 * sig2)).reshape(fp.shape + (1,) * (v.ndim - 2)) * v for k, v in dz.items()}
    g1 = {k: jnp.mean(v, axis=1) for k, v in p.items()}
    g0 = {k: jnp.mean(v, axis=1) for k, v in q.items()}
    var = lambda t, m: sum(jnp.sum(jnp.square(t[k] - m[k][:, None]).reshape(t[k].shape[:2] + (-1,)), axis=-1)
                           for k in t).sum(axis=1) / (K - 1) / K  # (n,): trace of the mean's covariance
    V1, V0 = _shrink(var(p, g1), K), _shrink(var(q, g0), K)
    tot = V0 + V1
    a_star = jnp.where(tot > 0, V0 / jnp.where(tot > 0, tot, 1.0), 1.0)
    bias = jnp.sqrt(sum(jnp.sum(jnp.square(g1[k] - g0[k]).reshape(g1[k].shape[0], -1), axis=-1) for k in g1))
    ok = a_star * bias <= cfg.alpha_conf * jnp.sqrt(V0 + V1)
    alpha = jnp.where(ok, a_star, 0.0)
    ok_f = jnp.isfinite(alpha)
    alpha = jnp.where(ok_f, alpha, 0.0)
    G = {k: alpha.reshape((-1,) + (1,) * (g1[k].ndim - 1)) * g1[k]
         + (1 - alpha).reshape((-1,) + (1,) * (g1[k].ndim - 1)) * g0[k] for k in g1}
    info["alpha"] = jnp.mean(alpha)
    info["fallback"] = jnp.mean((~ok).astype(alpha.dtype))
    loss, gg = _combine(obj, 0.5 * jnp.mean(fp + fm, axis=1), G, clip)
    return done(loss, per, gg)


def candidate_loss(cfg: OptimizerConfig, obj: Objective, z: dict, sc: Scenarios, boundary, dz: dict | None):
    """The batch loss at ``z`` on the same scenarios, noise and offsets as the estimate (the guard)."""
    e = known_estimator(cfg)
    if e in DETERMINISTIC:  # windowed: its loss is the full objective's value
        return obj.loss(z, sc, boundary, dz)[0]
    fp, _ = _runs_values(obj, z, sc, boundary, dz)
    if e in ("smoothing", "trimmed"):
        F = jnp.mean(fp, axis=1)
    else:
        fm, _ = _runs_values(obj, z, sc, boundary, _neg(dz))
        F = 0.5 * jnp.mean(fp + fm, axis=1)
    if _has_barrier(obj):  # the barrier at z, as the estimate has it
        return obj.aggregate(F) + obj.barrier(obj.params_at(z, boundary), sc)
    return obj.aggregate(F)
