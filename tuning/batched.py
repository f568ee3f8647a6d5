"""Batched per-problem tuning: ``N`` independent gain sets tuned at once (one per membrane, say).

    from tuning import load_config, tune_batched
    cfg = load_config("tuning/configs/paper_single_layer.toml")
    res = tune_batched(cfg, [(2e4, 6e5, 1.5), (5e4, 3e6, 1.7)])     # membranes (lam, gamma, nu)
    res[0]["params"], res[0]["objective"]                          # tuned parameters, final objective

Each problem is the config's training scenario product (frequencies x plant variations x noise seeds)
on its own membrane, or any :class:`tuning.objective.Scenarios` batch (all of the same size). The
tuner's step is ``vmap``-ped over problems (:class:`tuning.optimize.BatchedTuner`): one compile, one
batched call per step. A problem tuned in the batch follows the path it follows alone, to rounding.
``jaxforce tune --per-scenario membrane`` runs it from the command line.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxforce import ParameterError
from jaxforce.sweep import PHYSICAL_LIMITS
from jaxforce.validation import check_range

from .config import ScenarioConfig, TuneConfig, check, start_params
from .objective import Scenarios, build_scenarios, make_objective
from .optimize import BatchedTuner, Tuner


def scenarios_for_membrane(sc: ScenarioConfig, lam: float, gamma: float, nu: float) -> Scenarios:
    """The scenario product of ``sc`` (frequencies x plant variations x seeds) on one membrane, whose
    values must lie in the sweep's physical limits (:data:`jaxforce.sweep.PHYSICAL_LIMITS`: ``nu`` in (1, 5],
    ``lam > 0``, ``gamma >= 0``)."""
    for name, v in (("lam", lam), ("gamma", gamma), ("nu", nu)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.number)):
            raise ParameterError(f"tune_batched: membrane {name} = {v!r}; allowed: a number")
        lo, hi, lo_open = PHYSICAL_LIMITS[f"membrane.{name}"]
        check_range("tune_batched: membrane", name, float(v), lo, hi, lo_open=lo_open)
    one = dataclasses.replace(sc, membranes=("single_layer",), n_sampled=0)
    s, _ = build_scenarios(one)
    full = lambda v: jnp.full_like(s.lam, v)
    return s._replace(lam=full(lam), gamma=full(gamma), nu=full(nu))


def split_by_membrane(sc: ScenarioConfig) -> tuple[list[Scenarios], list[str]]:
    """One problem per membrane of a scenario set (its presets and sampled membranes)."""
    s, mems = build_scenarios(sc)
    ids = np.asarray(s.membrane_id)
    return [s.take(jnp.asarray(np.flatnonzero(ids == i))) for i in range(len(mems.names))], list(mems.names)


def _as_problem(cfg: TuneConfig, p: Any) -> Scenarios:
    if isinstance(p, Scenarios):
        return p
    try:
        lam, gamma, nu = (float(v) for v in p)
    except (TypeError, ValueError):
        raise ParameterError(f"tune_batched: a problem must be a Scenarios batch or a membrane (lam, gamma, nu); "
                             f"got {p!r}") from None
    return scenarios_for_membrane(cfg.train, lam, gamma, nu)


def tune_batched(cfg: TuneConfig, problems: Sequence[Any], *, seeds: Sequence[int] | None = None,
                 progress: bool = False) -> list[dict]:
    """Tune one parameter set per problem, all problems at once.

    Args:
      cfg: a config (its controller, tuned parameters, objective and optimizer; its training set
        gives the frequencies, plant variations and seeds of a membrane problem), checked again here
        by :func:`tuning.config.check` (its baseline budget excepted): ParameterError before any compile.
      problems: membranes ``(lam, gamma, nu)`` or :class:`Scenarios` batches of equal size.
      seeds: one run seed per problem (default: ``cfg.seed`` for every problem, so a problem's
        result does not depend on which batch it is tuned in).

    Returns:
      one dict per problem: ``params`` (the tuned controller parameters, exact sign),
      ``values`` (the tuned scalars by path), ``z`` (and ``z_final``, the last iterate), ``objective`` (the exact-sign objective on
      the problem's scenarios at the returned point), ``start_objective``, ``picked``
      (``final`` or ``best_batch`` iterate, whichever is lower), ``sims``, ``skipped``, ``history``,
      ``estimator`` (the one used) and ``estimator_choice`` (``auto``'s evidence, or None). With
      ``estimator = "auto"`` each problem gets the estimator it would get alone (:mod:`tuning.auto`),
      and the problems are tuned in one batch per estimator chosen.
    """
    from . import certify as cert

    rp = check(cfg, baseline=False)  # as the CLI checks it (a dataclasses.replace skips from_dict); no baseline runs
    if not len(problems):
        raise ParameterError("tune_batched: the list of problems is empty; allowed: at least one problem")
    trains = [_as_problem(cfg, p) for p in problems]
    seeds = [cfg.seed] * len(trains) if seeds is None else list(seeds)
    if len(seeds) != len(trains):
        raise ParameterError(f"tune_batched: {len(seeds)} seeds for {len(trains)} problems; allowed: one per problem")
    ctrl, _ = start_params(cfg)
    obj = make_objective(ctrl, rp, cfg.train, cfg.objective, checkpoint=True,
                         radius_max=cfg.optimizer.radius_max)
    z0 = rp.init()
    # "auto" chooses for each problem what it would choose alone; each estimator is one compiled step, so
    # the problems are tuned in one batch per chosen estimator (one batch for a named estimator)
    batch = cfg.optimizer.batch_for(trains[0].size)
    from .auto import resolve_each

    choices = resolve_each(cfg.optimizer, obj, trains, z0, batch)
    states: list = [None] * len(trains)
    for opt in dict.fromkeys(c for c, _ in choices):
        idx = [i for i, (c, _) in enumerate(choices) if c == opt]
        bt = BatchedTuner(Tuner(obj, trains[idx[0]], opt, cfg.seed), [trains[i] for i in idx])
        for i, st in zip(idx, bt.run(bt.init([z0] * len(idx), [seeds[i] for i in idx]), progress=progress)):
            states[i] = st
    ev = jax.jit(jax.vmap(lambda z, sc: obj.loss(z, sc, 0.0)[0]))
    stack = lambda zs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *zs)
    sc_all = stack(trains)
    final = np.asarray(ev(stack([s.z for s in states]), sc_all), dtype=float)
    best = np.asarray(ev(stack([s.best_z for s in states]), sc_all), dtype=float)
    start = np.asarray(ev(stack([z0] * len(trains)), sc_all), dtype=float)
    out = []
    for i, st in enumerate(states):
        use_best = np.isfinite(best[i]) and (not np.isfinite(final[i]) or best[i] < final[i])
        z = st.best_z if use_best else st.z
        params = cert.exact(rp.to_params(z))
        out.append({"params": params, "values": {k: np.asarray(v).tolist() for k, v in rp.values(z).items()},
                    "z": z, "z_final": st.z, "objective": float(best[i] if use_best else final[i]),
                    "start_objective": float(start[i]), "picked": "best_batch" if use_best else "final",
                    "sims": st.sims, "skipped": st.n_skipped, "history": st.history,
                    "estimator": choices[i][0].estimator, "estimator_choice": choices[i][1]})
    return out
