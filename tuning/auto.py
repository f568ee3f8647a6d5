"""``estimator = "auto"``: pick the gradient estimator from the start point's pathwise derivatives.

The comparison study (docs/tuning.md, "Estimators vs pycma") splits its problems in two kinds:

* smooth ones (the paper and the 117-scalar problems), where ``pathwise`` is the best gradient
  method and the sampling estimators lose 2-16 %;
* rough ones (the robust problems: half the training loops limit-cycle at the start), where
  ``pathwise`` stays at its start, 60 % behind pycma, and ``zero_order`` with a trust region
  (``guard_scale = 8``) reaches pycma.

The two kinds differ at the start point by five orders of magnitude in one number, the relative
sensitivity of each training scenario's objective, ``|dJ_i/dz| / J_i`` (``z``: the tuner's
log-space coordinates, so it is the relative change of ``J_i`` per unit relative change of the
gains). It is at most 0.6 on the paper problem and 3e4-4e5 on the robust ones: a scenario whose
loop oscillates or loses contact has an exact but huge derivative. ``auto`` measures it on the
training set (its fixed noise, at the first step's SMC boundary layer) and takes

* ``pathwise`` with the config's settings where every scenario is below :data:`ROUGH_RATIO`;
* else the rough-objective recipe :func:`rough_recipe`: ``zero_order`` with 2 antithetic pairs, the
  guard on and a trust region of at least 8, with its iterations cut so that the run costs the
  simulations the config's ``iterations`` of ``pathwise`` would.

The choice is a pure function of the config and the start point, so a resumed run makes it again
the same way; the report records it (:func:`evidence`).

    python -m tuning.auto --config tuning/configs/tissue_box_proposed.toml ...   # what auto would pick, and why
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxforce.batch import vmap_runs

from .config import OptimizerConfig
from .objective import Objective, Scenarios, value_and_grad

ROUGH_RATIO = 100.0
"""A scenario is rough when ``|dJ_i/dz| > ROUGH_RATIO * J_i`` at the start (the spike ratio of
:func:`tuning.pipeline.gradient_spikes`, per scenario): a 1 % change of the gains would change its
objective by more than itself."""

ROUGH_SAMPLES = 2
ROUGH_GUARD_SCALE = 8.0


def is_auto(cfg: OptimizerConfig) -> bool:
    return cfg.estimator == "auto"


def _ratios(obj: Objective, boundary: float, forward: bool):
    """``(z, train) -> |dJ_i/dz| / J_i`` per scenario of ``train`` (a traceable function)."""

    def one(z, s):
        (J, _), g = value_and_grad(lambda y: (obj.one(obj.params_at(y, boundary), s).J, None), forward)(z)
        gn = jnp.sqrt(sum(jnp.sum(jnp.square(v)) for v in g.values()))
        r = gn / jnp.abs(J)
        return jnp.where(jnp.isfinite(r), r, jnp.inf)

    return lambda z, train: vmap_runs(one, in_axes=(None, 0))(z, train)


def start_sensitivity(obj: Objective, train: Scenarios, z0: dict, boundary: float, forward: bool) -> np.ndarray:
    """``|dJ_i/dz| / J_i`` of every scenario of ``train`` at ``z0`` (shape ``(N,)``, dimensionless;
    ``inf`` where ``J_i`` or its gradient is not finite), by the tuner's gradient mode."""
    return np.asarray(jax.jit(_ratios(obj, boundary, forward))(z0, train), float)


def rough_recipe(cfg: OptimizerConfig, batch: int) -> OptimizerConfig:
    """The estimator for a rough objective (``zero_order``, see the module docstring), with at most the
    simulations of ``cfg.iterations`` ``pathwise`` steps (with or without the guard, as ``cfg`` says)
    on a batch of ``batch`` scenarios, and at least one step."""
    pathwise = dataclasses.replace(cfg, estimator="pathwise")
    rough = dataclasses.replace(cfg, estimator="zero_order", samples=ROUGH_SAMPLES, guard=True,
                                guard_scale=max(float(cfg.guard_scale), ROUGH_GUARD_SCALE),
                                smoothing_start=None, smoothing_end=None)
    sims = cfg.iterations * pathwise.sims_per_step(batch)
    return dataclasses.replace(rough, iterations=max(1, sims // rough.sims_per_step(batch)))


def choose(cfg: OptimizerConfig, sensitivity: np.ndarray, batch: int) -> OptimizerConfig:
    """The optimizer config ``auto`` resolves to, given :func:`start_sensitivity` (any shape)."""
    if np.max(sensitivity) > ROUGH_RATIO:
        return rough_recipe(cfg, batch)
    return dataclasses.replace(cfg, estimator="pathwise")


def evidence(chosen: OptimizerConfig, sensitivity: np.ndarray) -> dict[str, Any]:
    """What the report keeps of the choice."""
    s = np.asarray(sensitivity, float).ravel()
    return {"estimator": chosen.estimator, "iterations": chosen.iterations, "guard_scale": chosen.guard_scale,
            "samples": chosen.n_samples, "threshold": ROUGH_RATIO,
            "sensitivity_max": float(np.max(s)) if math.isfinite(np.max(s)) else None,
            "sensitivity_median": float(np.median(s)) if math.isfinite(np.median(s)) else None,
            "rough_scenarios": int(np.sum(s > ROUGH_RATIO)), "scenarios": int(s.size)}


def _prepare(cfg: OptimizerConfig, z0: dict):
    from .config import count_scalars, uses_forward_mode
    from .optimize import boundary_at

    return boundary_at(cfg, 0), uses_forward_mode(cfg, count_scalars(z0))


def _decide(cfg: OptimizerConfig, s: np.ndarray, batch: int) -> tuple[OptimizerConfig, dict]:
    chosen = choose(cfg, s, batch)
    chosen.check()
    return chosen, evidence(chosen, s)


def resolve(cfg: OptimizerConfig, obj: Objective, train: Scenarios, z0: dict,
            batch: int) -> tuple[OptimizerConfig, dict | None]:
    """``(config to tune with, evidence)``: ``cfg`` itself and ``None`` unless ``cfg.estimator`` is
    ``auto``; then the choice from ``train`` at ``z0`` (the tuner resolves it, :class:`tuning.optimize.Tuner`)."""
    if not is_auto(cfg):
        return cfg, None
    return _decide(cfg, start_sensitivity(obj, train, z0, *_prepare(cfg, z0)), batch)


def resolve_each(cfg: OptimizerConfig, obj: Objective, trains: list[Scenarios], z0: dict,
                 batch: int) -> list[tuple[OptimizerConfig, dict | None]]:
    """:func:`resolve` for each of several problems' training sets of one size, in one compiled call
    (:func:`tuning.batched.tune_batched`): each problem gets the choice it gets alone."""
    if not is_auto(cfg):
        return [(cfg, None)] * len(trains)
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *trains)
    S = np.asarray(jax.jit(jax.vmap(_ratios(obj, *_prepare(cfg, z0)), in_axes=(None, 0)))(z0, stacked), float)
    return [_decide(cfg, s, batch) for s in S]


def main(argv=None) -> int:
    """``python -m tuning.auto --config A.toml [B.toml ...]``: what ``auto`` picks for each config, and why."""
    from jaxforce.cli.main import guarded

    return guarded("python -m tuning.auto", lambda: _main(argv))


def _main(argv) -> int:
    from jaxforce.validation import ParameterError, Parser

    from . import config as tconfig

    ap = Parser(prog="python -m tuning.auto", description="the estimator `auto` picks for each tuning config "
                "(its start point and training set), with the evidence, without tuning")
    ap.add_argument("--config", nargs="+", required=True, metavar="TOML", help="tuning configs (TOML)")
    a = ap.parse_args(argv)
    cfgs = [tconfig.load(p, baseline=False) for p in a.config]  # every one checked before anything compiles
    dtypes = sorted({c.dtype for c in cfgs})
    if len(dtypes) > 1:
        raise ParameterError(f"--config: configs of dtypes {dtypes}; allowed: one dtype per call")
    from jaxforce._xla.flags import apply

    apply()
    jax.config.update("jax_enable_x64", dtypes[0] == "float64")
    from .config import build_reparam, start_params
    from .objective import build_scenarios, make_objective

    rows = ["| config | configured | scenarios | largest sensitivity | median | above "
            f"{ROUGH_RATIO:g} | auto picks |", "|---|---|---|---|---|---|---|"]
    for path, c in zip(a.config, cfgs):
        ctrl, _ = start_params(c)
        rp = build_reparam(c)
        train, _ = build_scenarios(c.train)
        obj = make_objective(ctrl, rp, c.train, c.objective, checkpoint=True, radius_max=c.optimizer.radius_max)
        opt = dataclasses.replace(c.optimizer, estimator="auto")
        chosen, ev = resolve(opt, obj, train, rp.init(), c.batch_size())
        f = lambda v: "inf" if v is None else f"{v:.3g}"
        rows.append(f"| `{path}` | {c.optimizer.estimator} | {ev['scenarios']} | {f(ev['sensitivity_max'])} | "
                    f"{f(ev['sensitivity_median'])} | {ev['rough_scenarios']} | {chosen.estimator}"
                    + (f" (guard_scale {chosen.guard_scale:g})" if chosen.estimator != "pathwise" else "") + " |")
        print(rows[-1], flush=True)
    print("\n" + "\n".join(rows))
    return 0


if __name__ == "__main__":  # pragma: no cover
    import sys

    sys.exit(main())
