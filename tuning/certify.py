"""Certification of a tuning result: stability report, exact-sign evaluation on training and held-out scenarios.

Every result is re-evaluated with the exact sign (``smc.boundary = 0``) and
checked by :func:`jaxforce.stability_report` (Property 1, discretised error
model, Lyapunov ``P``, linearised sampled closed loop). Evaluations are
summarised per noise seed first (mean over the other scenario axes), then as
mean and standard deviation over seeds: the "spread".
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

import jaxforce

from .objective import Objective, PerScenario, Scenarios
from .reparam import leaf_paths, set_paths


def exact(params: Any) -> Any:
    """``params`` with the exact sign (boundary 0) where it has an SMC boundary layer."""
    if "smc.boundary" in leaf_paths(params):
        return set_paths(params, {"smc.boundary": 0.0})
    return params


def stability(ctrl, params: Any, world) -> dict:
    """The stability report as a dict (``ok`` included); falls back to the Hurwitz test alone."""
    report = getattr(jaxforce, "stability_report", None)
    if report is None:  # the lead's module, before it is exported
        try:
            from jaxforce.analysis.stability import stability_report as report  # noqa: PLC0415
        except ImportError:
            report = None
    if report is not None:
        rep = report(ctrl, params, world)
        return rep.as_dict()
    hurwitz = getattr(jaxforce, "hurwitz", None)
    g = getattr(params, "gains", None)
    ok = bool(hurwitz(g)) if (hurwitz and g is not None) else None
    return {"ok": ok, "hurwitz": ok, "notes": ["jaxforce.stability_report not available: Hurwitz test only"]}


def certified(report: dict, radius_max: float = 1.0) -> bool:
    """The certificate: the stability report is ok and every sampled-loop radius is <= ``radius_max``."""
    radii = [float(r) for r in (report.get("loop_radius") or {}).values()]
    return bool(report.get("ok")) and all(r <= radius_max for r in radii)


def evaluate(objective: Objective, params: Any, sc: Scenarios) -> tuple[float, PerScenario]:
    """Exact-sign objective and per-scenario metrics for fixed ``params``."""
    fn = _eval_fn(objective)
    loss, per = fn(exact(params), sc)
    return float(loss), jax.tree_util.tree_map(np.asarray, per)


_CACHE: dict = {}


def _eval_fn(objective: Objective):
    key = id(objective)
    if key not in _CACHE:
        _CACHE[key] = (objective, jax.jit(objective.loss_params))
    return _CACHE[key][1]


def spread(per: PerScenario, sc: Scenarios) -> dict:
    """Mean and std over noise seeds of the scenario-mean RMSE / MaxAE and of the worst MaxAE (N)."""
    seeds = np.asarray(sc.seed)
    out = {}
    for name, red in (("rmse", np.mean), ("maxae", np.mean), ("maxae_worst", np.max), ("J", np.mean)):
        src = per.maxae if name == "maxae_worst" else getattr(per, name)
        vals = np.array([red(np.asarray(src)[seeds == s]) for s in np.unique(seeds)])
        out[name] = {"mean": float(vals.mean()), "std": float(vals.std(ddof=1)) if len(vals) > 1 else 0.0,
                     "per_seed": vals.tolist()}
    out["diverged"] = int(np.sum(jaxforce.is_diverged(np.asarray(per.code))))
    out["not_ok"] = int(np.sum(np.asarray(per.code) != 0))
    out["n_scenarios"] = int(np.size(seeds))
    out["n_seeds"] = int(len(np.unique(seeds)))
    return out


def by_frequency(per: PerScenario, sc: Scenarios) -> dict:
    """Mean RMSE and MaxAE (N) per reference frequency."""
    f = np.asarray(sc.freq)
    return {f"{v:g}": {"rmse": float(np.mean(np.asarray(per.rmse)[f == v])),
                       "maxae": float(np.mean(np.asarray(per.maxae)[f == v])),
                       "maxae_worst": float(np.max(np.asarray(per.maxae)[f == v]))}
            for v in np.unique(f)}


def certify(ctrl, params: Any, world, sets: dict[str, tuple[Objective, Scenarios]]) -> dict:
    """Stability report plus exact-sign evaluation on each named ``(objective, scenarios)`` set."""
    out = {"stability": stability(ctrl, exact(params), world), "sets": {}}
    for name, (objective, sc) in sets.items():
        loss, per = evaluate(objective, params, sc)
        out["sets"][name] = {"loss": loss, "spread": spread(per, sc), "by_frequency": by_frequency(per, sc)}
    return out
