"""The experiments' simulations, batched through the one batch runner (:mod:`jaxforce.batch`).

For one controller and world preset, every membrane x frequency x seed is a
run of one flat run axis, and the runs are grouped by duration (10 s at
0.2 Hz, 5 s at 0.5 and 1 Hz): each group is one :func:`jaxforce.batch.vmap_runs`
call with its own step count, so one compilation per distinct duration and the
scan's accumulators cover exactly the run. Every metric is
:func:`jaxforce.from_accumulators` of those sums; trajectories (the true
force only) are recorded only when figures need them.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxforce as jf
from jaxforce.batch import vmap_runs

from . import paper
from .config import MEMBRANES, Condition, Config


@dataclasses.dataclass
class RunSet:
    """Results of one controller in one condition at one frequency (``S`` seeds).

    Attributes:
      metrics: :class:`jaxforce.Metrics` field name -> ``(S,)`` array (units as there).
      status: ``(S,)`` status codes (0 ok).
      step: ``(S,)`` step at which a run diverged (-1 if ok).
      t: ``(T,)`` time, s.
      F_d: ``(T,)`` reference, N.
      F: ``(S, T)`` true force, N (float32), or None when no trajectory was recorded.
    """

    metrics: dict[str, np.ndarray]
    status: np.ndarray
    step: np.ndarray
    t: np.ndarray
    F_d: np.ndarray
    F: np.ndarray | None

    @property
    def error(self) -> np.ndarray:
        """``(S, T)`` force error ``F_d - F``, N."""
        if self.F is None:
            raise ValueError("this RunSet was simulated without trajectories (record=False)")
        return self.F_d[None, :] - self.F


def _stack(trees: list) -> Any:
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def duration_groups(durations: dict[float, float], Ts: float) -> dict[int, tuple[float, ...]]:
    """Step count -> the frequencies simulated for that many steps (one compilation each)."""
    groups: dict[int, list[float]] = {}
    for f, d in durations.items():
        groups.setdefault(max(1, int(round(d / Ts))), []).append(f)
    return {n: tuple(fs) for n, fs in groups.items()}


@functools.lru_cache(maxsize=64)
def _batched(name: str, n_steps: int, effort_window: float, record: bool, nu: float | None):
    """The jitted batch of runs ``f(params, worlds, refs, keys)`` (params shared, the rest one row per run).

    Cached per structure, so that the same controller with other gain values
    (tuned sets, another config) reuses the compiled program.
    """
    ctrl = jf.controller(name)
    opts = jf.SimOptions(record=record, effort_window=effort_window)

    def one(params, w, r, k):
        if nu is not None:
            w = w.replace(membrane=w.membrane.replace(nu=nu))
        # allow_unstable: the caller ran the controller's check on the concrete gains
        res = jf.simulate(ctrl, params, w, r, k, n_steps=n_steps, options=opts, allow_unstable=True)
        out = {"metrics": jf.metrics(res)._asdict(), "code": res.status.code, "step": res.status.step}
        if record:
            out["F"] = res.traj.F
        return out

    return jax.jit(vmap_runs(one, in_axes=(None, 0, 0, 0)))


def simulate_runs(name: str, params, world_preset: str, membranes: tuple[str, ...], freqs: tuple[float, ...],
                  seeds: int, n_steps: int, effort_window: float, record: bool) -> dict[tuple[str, float], RunSet]:
    """``membranes x freqs x seeds`` runs of ``n_steps`` steps for controller ``name``: one batched call.

    The Hunt-Crossley exponent is passed as a Python float when every membrane
    has the same one (1.5 for both presets), so the loop keeps its cheap exact
    power (:func:`jaxforce.simulate`), as a single run does.
    """
    ctrl = jf.controller(name)
    ctrl.check(params)  # on concrete gains, in Python (under jit some checks would see tracers)
    base = jf.world(world_preset)
    worlds = [jf.world(world_preset, m) for m in membranes]
    nus = {float(w.membrane.nu) for w in worlds}
    nu = nus.pop() if len(nus) == 1 else None
    runs = [(m, f, s) for m in membranes for f in freqs for s in range(seeds)]
    w_all = _stack([worlds[membranes.index(m)] for m, _, _ in runs])
    r_all = _stack([jf.sinusoid(f) for _, f, _ in runs])
    k_all = jnp.stack([jax.random.PRNGKey(s) for _, _, s in runs])
    fn = _batched(ctrl.name, n_steps, float(effort_window), bool(record), nu)
    got = jax.device_get(jax.block_until_ready(fn(params, w_all, r_all, k_all)))
    t = np.arange(n_steps) * base.Ts
    out = {}
    for m in membranes:
        for f in freqs:
            idx = np.array([i for i, (mi, fi, _) in enumerate(runs) if mi == m and fi == f])
            F_d, _ = jf.reference_at(jf.sinusoid(f), jnp.asarray(t))
            out[(m, f)] = RunSet(
                metrics={k: np.asarray(v, dtype=float)[idx] for k, v in got["metrics"].items()},
                status=np.asarray(got["code"])[idx],
                step=np.asarray(got["step"])[idx],
                t=t,
                F_d=np.asarray(F_d, dtype=float),
                F=np.asarray(got["F"], dtype=np.float32)[idx] if record else None,
            )
    return out


class Simulations:
    """Lazily computed, cached simulations of a run (so parts share them).

    Args:
      cfg: the run's :class:`~experiments.config.Config`.
      record: record the true force (for figures).
    """

    def __init__(self, cfg: Config, record: bool = False):
        self.cfg = cfg
        self.record = record
        self._cache: dict[tuple, dict[tuple[str, float], RunSet]] = {}
        self.sim_seconds = 0.0

    def get(self, name: str, world_preset: str, membranes: tuple[str, ...]) -> dict[tuple[str, float], RunSet]:
        """Every frequency of controller ``name`` on ``world_preset`` for each membrane."""
        key = (name, world_preset, membranes)
        if key not in self._cache:
            t0 = time.perf_counter()
            cfg = self.cfg
            res: dict[tuple[str, float], RunSet] = {}
            for n, freqs in duration_groups(cfg.durations(), jf.world(world_preset).Ts).items():
                res.update(simulate_runs(name, cfg.params_for(name), world_preset, membranes, freqs, cfg.seeds, n,
                                         cfg.effort_window(), self.record))
            self._cache[key] = res
            self.sim_seconds += time.perf_counter() - t0
        return self._cache[key]

    def condition(self, name: str, cond: Condition) -> dict[float, RunSet]:
        """Runs of ``name`` in ``cond`` by frequency (the main world's two membranes share a call)."""
        mems = MEMBRANES if cond.world == self.cfg.world else (cond.membrane,)
        runs = self.get(name, cond.world, mems)
        return {f: runs[(cond.membrane, f)] for f in paper.FREQS}
