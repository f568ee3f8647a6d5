"""Derivative-free baseline on the same objective and simulation budget: pycma's CMA-ES (or random search).

The yardstick is ``cma.CMAEvolutionStrategy`` (pycma, Hansen et al.) with its standard settings
(default population ``4 + floor(3 ln n)`` for ``n`` tuned scalars unless ``[baseline] popsize`` sets
one; default recombination, step-size and covariance adaptation), run in the tuner's unconstrained
``z``: bounds are handled by the same reparametrisation as the gradient tuner's (a bounded parameter
is a sigmoid of its ``z``), so pycma itself runs unbounded.

Candidates of one generation are evaluated together with ``jax.vmap`` over ``z`` (and over
scenarios inside the objective). The budget is counted in simulations (one scenario run = one
simulation): a generation of P candidates on B scenarios costs P B, and the baseline runs
``budget // (P B)`` whole generations, so it never exceeds its budget; a budget below one
generation is refused (:class:`jaxforce.ParameterError`, checked before anything compiles by
:func:`tuning.config.check`). The objective is the exact-sign one (boundary 0) on the same
scenario batches as the gradient tuner (same minibatch and noise stream).

The hand-written CMA-ES that this module held before is gone: pycma reaches 1e-7 on a 6-D
ellipsoid where it reached 0.12 at equal evaluations.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxforce import ParameterError

from .objective import Objective, Scenarios


def default_popsize(n: int) -> int:
    """pycma's default population size for ``n`` scalars."""
    return 4 + int(3 * math.log(n))


def generations(budget: int, popsize: int, batch: int, method: str = "cmaes", field: str = "baseline.budget") -> int:
    """Whole generations within ``budget`` simulations; ParameterError (naming ``field``) when not even one fits."""
    per_gen = popsize * batch
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < per_gen:
        raise ParameterError(f"{field} = {budget!r} simulations is smaller than one {method} generation "
                             f"(popsize {popsize} x {batch} scenarios = {per_gen} simulations); "
                             f"allowed: >= {per_gen}")
    return int(budget) // per_gen


class PyCMA:
    """A thin ask/tell wrapper of ``cma.CMAEvolutionStrategy`` (standard settings, quiet, seeded)."""

    def __init__(self, x0: np.ndarray, sigma0: float, popsize: int | None, seed: int):
        import cma

        opts = {"verbose": -9, "seed": int(seed) + 1, "verb_log": 0, "verb_disp": 0}  # pycma: seed 0 = random
        if popsize:
            opts["popsize"] = int(popsize)
        self.es = cma.CMAEvolutionStrategy(np.asarray(x0, float), float(sigma0), opts)
        self.popsize = int(self.es.popsize)

    def ask(self) -> np.ndarray:
        self._X = self.es.ask()
        return np.asarray(self._X)

    def tell(self, f: np.ndarray) -> None:
        f = np.asarray(f, dtype=float)
        fin = f[np.isfinite(f)]
        worst = (float(fin.max()) + 1.0 + abs(float(fin.max()))) if fin.size else 1e300
        self.es.tell(self._X, np.where(np.isfinite(f), f, worst).tolist())

    @property
    def mean(self) -> np.ndarray:
        return np.asarray(self.es.result.xfavorite)


def run_baseline(objective: Objective, batch_fn: Callable[[int], Scenarios], z0: dict, *, method: str,
                 popsize: int, sigma0: float, budget: int, seed: int,
                 eval_fn: Callable[[dict], float] | None = None, progress: bool = True,
                 eval_every: int = 1, callback: Callable[[int, dict], None] | None = None) -> dict:
    """Minimise the exact-sign objective without gradients within ``budget`` simulations.

    Args:
      objective: the same objective as the gradient tuner.
      batch_fn: ``generation -> Scenarios``: the batch of that generation.
      z0: start point (the tuner's ``z``).
      method: ``cmaes`` (pycma) or ``random`` (Gaussian samples around the best point so far,
        with ``sigma0`` shrinking as ``1/sqrt(1 + generation)``).
      popsize: candidates per generation (0: pycma's default for the dimension).
      budget: simulations allowed (scenario runs); never exceeded.
      eval_fn: exact-sign objective on the full training set, for the learning curve (every
        ``eval_every`` generations and at the last one).
      callback: ``(generation, {"sims", "z"})`` after each generation (the comparison's held-out curve).

    Returns:
      dict with ``history`` (per generation: sims, best and mean batch loss, mean's eval),
      ``z`` (the final mean, or the best point for random search), ``sims``, ``wall_s``.
    """
    from tqdm import tqdm

    flat0, unravel = ravel_pytree(z0)
    x0 = np.asarray(flat0)
    pop = int(popsize) if popsize else default_popsize(x0.size)

    def pop_loss(X, sc):
        return jax.vmap(lambda x: objective.loss(unravel(x), sc, 0.0)[0])(X)

    pop_loss = jax.jit(pop_loss)
    batch0 = batch_fn(0)
    gens = generations(budget, pop, batch0.size, method)
    cma_ = PyCMA(x0, sigma0, pop, seed) if method == "cmaes" else None
    rng = np.random.default_rng(np.random.SeedSequence([seed, 4242]))
    best_x, best_f = x0.copy(), math.inf
    hist, sims, t0 = [], 0, time.perf_counter()
    bar = tqdm(total=gens, disable=not progress, desc=f"baseline {method}", dynamic_ncols=True)
    for g in range(gens):
        sc = batch0 if g == 0 else batch_fn(g)
        if cma_ is not None:
            X = cma_.ask()
        else:
            X = best_x + sigma0 / math.sqrt(1 + g) * rng.standard_normal((pop, x0.size))
        if sims + X.shape[0] * sc.size > budget:  # cannot happen with whole generations; a hard stop
            break
        f = np.asarray(pop_loss(jnp.asarray(X, dtype=jnp.result_type(float)), sc), dtype=float)
        sims += X.shape[0] * sc.size
        if cma_ is not None:
            cma_.tell(f)
        i = int(np.argmin(np.where(np.isfinite(f), f, np.inf)))
        if f[i] < best_f:
            best_f, best_x = float(f[i]), X[i].copy()
        cur = cma_.mean if cma_ is not None else best_x
        rec = {"generation": g, "sims": sims, "batch_best": float(np.min(f)), "batch_mean": float(np.mean(f))}
        if eval_fn is not None and (g % max(1, eval_every) == 0 or g == gens - 1):
            rec["eval_exact"] = float(eval_fn(unravel(jnp.asarray(cur))))
        if callback is not None:
            callback(g, {"sims": sims, "z": unravel(jnp.asarray(cur))})
        hist.append(rec)
        bar.set_postfix_str(f"gen={g} best={np.min(f):.4g} eval={rec.get('eval_exact', float('nan')):.4g}")
        bar.update(1)
    bar.close()
    final = cma_.mean if cma_ is not None else best_x
    return {"method": method, "history": hist, "z": unravel(jnp.asarray(final)), "sims": sims,
            "generations": gens, "popsize": pop, "wall_s": time.perf_counter() - t0, "budget": int(budget)}
