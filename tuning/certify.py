"""Certification of a tuning result: stability report, exact-sign evaluation on training and held-out scenarios.

Every result is re-evaluated with the exact sign (``smc.boundary = 0``) and
checked by :func:`jaxforce.stability_report` (Property 1, discretised error
model, Lyapunov ``P``, linearised sampled closed loop) on the nominal world,
and by the sampled-loop radius on every scenario world of every set
(:func:`scenario_radii`: each training and held-out membrane and plant
variation). Evaluations are
summarised per noise seed first (mean over the other scenario axes), then as
mean and standard deviation over seeds: the "spread".
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import jax
import jax.numpy as jnp
import numpy as np

import jaxforce
from jaxforce._pytree import strong_floats

from .objective import Objective, PerScenario, Scenarios, distinct_worlds


exact = jaxforce.analysis.stability.exact_sign
"""``params`` with the exact sign (boundary 0) where it has an SMC boundary layer."""


def stability(ctrl, params: Any, world) -> dict:
    """The nominal world's stability report (:func:`jaxforce.stability_report`) as a dict, ``ok`` included."""
    return jaxforce.stability_report(ctrl, params, world).as_dict()


CERTIFICATE_VERDICTS = jaxforce.analysis.stability.CERTIFICATE_VERDICTS
"""The stability report's verdicts the certificate needs (defined once in :mod:`jaxforce.analysis.stability`)."""


def certified(report: dict, radius_max: float = 1.0, scenario_radii: Iterable[dict] = ()) -> bool:
    """The certificate: no verdict of :data:`CERTIFICATE_VERDICTS` fails in the nominal report, and every
    sampled-loop radius, the nominal world's and each scenario world's (records of
    :func:`scenario_radii`), is <= ``radius_max``."""
    return violation(report, radius_max, scenario_radii) == 0.0


def violation(report: dict, radius_max: float = 1.0, scenario_radii: Iterable[dict] = ()) -> float:
    """How far a point is from the certificate: 0 when :func:`certified`; ``inf`` when a verdict other
    than the sampled loop fails (Property 1, Lyapunov, Theorem 1); else the worst radius (nominal or
    scenario world) minus ``radius_max`` (dimensionless), what the barrier and the guard push down."""
    verdicts = report.get("verdicts", {})
    if any(verdicts.get(k) is False for k in CERTIFICATE_VERDICTS if k != "sampled_loop"):
        return math.inf
    radii = [float(r) for r in (report.get("loop_radius") or {}).values()]
    radii += [float(rec["max"]) for rec in scenario_radii]
    if verdicts.get("sampled_loop") is not False and all(r <= radius_max for r in radii):
        return 0.0
    # not certified: some radius is >= 1 or above the margin (a positive gap; the tiniest one at r = 1 exactly)
    return max(max(radii) - radius_max, math.ulp(1.0))


def scenario_radii(objective: Objective, params: Any, sc: Scenarios) -> dict:
    """The certificate on every distinct world of ``sc`` (membrane and plant scales; frequency and
    noise seed do not enter it), exact sign.

    Returns ``{"forces": [N], "membrane_id": [U], "b_scale": [U], "m_scale": [U], "radius": U x F
    nested list, "max": float, "worst": {membrane_id, b_scale, m_scale, force}}``, radii dimensionless.
    """
    idx = np.asarray(distinct_worlds(sc))
    r = np.asarray(_jitted(objective, "radii")(exact(params), sc.take(jnp.asarray(idx))), dtype=float)
    r = np.where(np.isfinite(r), r, np.inf)
    w, f = np.unravel_index(int(np.argmax(r)), r.shape)
    mid, bs, ms = (np.asarray(a)[idx] for a in (sc.membrane_id, sc.b_scale, sc.m_scale))
    return {"forces": [float(F) for F in objective.cfg.radius_forces], "membrane_id": mid.tolist(),
            "b_scale": bs.tolist(), "m_scale": ms.tolist(), "radius": r.tolist(), "max": float(r.max()),
            "worst": {"membrane_id": int(mid[w]), "b_scale": float(bs[w]), "m_scale": float(ms[w]),
                      "force": float(objective.cfg.radius_forces[f])}}


def evaluate(objective: Objective, params: Any, sc: Scenarios) -> tuple[float, PerScenario]:
    """Exact-sign objective and per-scenario metrics for fixed ``params``."""
    fn = _jitted(objective, "loss_params")
    loss, per = fn(exact(params), sc)
    return float(loss), jax.tree_util.tree_map(np.asarray, per)


_CACHE: dict = {}


def _jitted(objective: Objective, method: str):
    """``jax.jit`` of ``objective.<method>(params, sc)``, compiled once per objective (kept alive beside it)
    for every point: a start read from a file (Python floats) and a tuned one (arrays) alike."""
    key = (method, id(objective))
    if key not in _CACHE:
        fn = jax.jit(getattr(objective, method))
        _CACHE[key] = (objective, lambda params, sc: fn(strong_floats(params), sc))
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
    """Stability report (nominal ``world``) plus, on each named ``(objective, scenarios)`` set, the
    exact-sign evaluation and the certificate of every scenario world (:func:`scenario_radii`)."""
    out = {"stability": stability(ctrl, exact(params), world), "sets": {}}
    for name, (objective, sc) in sets.items():
        loss, per = evaluate(objective, params, sc)
        out["sets"][name] = {"loss": loss, "spread": spread(per, sc), "by_frequency": by_frequency(per, sc),
                             "radius": scenario_radii(objective, params, sc)}
    return out


def record_certified(record: dict, radius_max: float = 1.0) -> bool:
    """:func:`certified` for a record of :func:`certify`: the nominal report and every set's scenario worlds."""
    return certified(record["stability"], radius_max, [s["radius"] for s in record["sets"].values()])
