"""Gradient-based tuning: optax Adam (clipped, ``apply_if_finite``, LR schedule), annealed SMC boundary layer,
atomic checkpoints and exact resume.

The loop state is a :class:`TuneState`; one step is a single jitted function
of arrays (``z``, optimizer state, scenario batch, boundary, fault injection),
so steps never retrace. Non-finite losses or gradients are turned into a
skipped update by ``optax.apply_if_finite`` and counted; the parameters and
the best point only ever hold finite values, so they never reach a
checkpoint. A checkpoint (``checkpoint.npz``: every array of the state, the
history as JSON, the config fingerprint) is written to a temporary file and
``os.replace``-d, so killing the process at any moment leaves the previous
or the new checkpoint, never a torn one.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxforce import ParameterError
from jaxforce.batch import batch_mesh, pad_batch, shard_runs
from jaxforce.io import atomic_savez

from . import estimators
from .config import OptimizerConfig, count_scalars, uses_forward_mode
from .objective import Objective, Scenarios, distinct_worlds, summarize


def lr_schedule(cfg: OptimizerConfig) -> optax.Schedule:
    T = cfg.iterations
    if cfg.schedule == "constant":
        main = optax.constant_schedule(cfg.lr)
    elif cfg.schedule == "cosine":
        main = optax.cosine_decay_schedule(cfg.lr, max(1, T - cfg.warmup), alpha=cfg.lr_final_frac)
    else:
        main = optax.exponential_decay(cfg.lr, max(1, T - cfg.warmup), cfg.lr_final_frac)
    if cfg.warmup:
        return optax.join_schedules([optax.linear_schedule(0.0, cfg.lr, cfg.warmup), main], [cfg.warmup])
    return main


def make_optimizer(cfg: OptimizerConfig) -> optax.GradientTransformation:
    inner = optax.chain(optax.clip_by_global_norm(cfg.clip_norm), optax.adam(lr_schedule(cfg)))
    return optax.apply_if_finite(inner, cfg.max_consecutive_errors)


def smoothing_at(cfg: OptimizerConfig, it: int) -> float:
    """Randomised-smoothing std at step ``it``: linear from ``smoothing_start`` to ``smoothing_end``."""
    frac = it / max(1, cfg.iterations - 1)
    return float(cfg.sigma_start + (cfg.sigma_end - cfg.sigma_start) * frac)


def boundary_at(cfg: OptimizerConfig, it: int) -> float:
    """SMC boundary layer at step ``it``: geometric from ``boundary_start`` to ``boundary_end``."""
    b0, b1 = cfg.boundary_start, cfg.boundary_end
    if b0 <= 0 or b1 <= 0:
        frac = it / max(1, cfg.iterations - 1)
        return float(b0 + (b1 - b0) * frac)
    return float(b0 * (b1 / b0) ** (it / max(1, cfg.iterations - 1)))


class TuneState(NamedTuple):
    """Everything a resumed run needs (all saved in the checkpoint)."""

    z: dict
    opt_state: Any
    key: Any
    iteration: int
    best_z: dict
    best_loss: float
    n_skipped: int
    sims: int
    history: list
    step_scale: float = 1.0


def _tree_finite(tree) -> Any:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(l)) for l in jax.tree_util.tree_leaves(tree)]))


class Tuner:
    """The gradient tuner for one objective.

    Args:
      objective: the training objective.
      train: the full training set.
      cfg: optimizer settings.
      seed: run seed (minibatches and noise).
      eval_fn: optional ``z -> float`` exact-sign objective on the full training
        set (monitoring curve every ``cfg.eval_every`` steps).
      violation: optional ``z -> float``, 0 where ``z`` satisfies a constraint
        (the stability certificate) and how far it is from it elsewhere;
        checked on every proposed point when ``cfg.guard`` is on. A point that
        fails it is rejected like a step that raises the loss, unless the
        current point fails it by more (a step back towards the constraint
        from an uncertified start is taken).

    ``estimator = "auto"`` is resolved here (:mod:`tuning.auto`), on ``train`` at the objective's start
    point ``objective.reparam.init()``: the resolved config is :attr:`cfg`, the evidence
    :attr:`estimator_choice` (None for a named estimator).
    """

    def __init__(self, objective: Objective, train: Scenarios, cfg: OptimizerConfig, seed: int,
                 eval_fn: Callable | None = None, violation: Callable | None = None):
        # "auto" becomes a concrete estimator here, from the start point's sensitivities on the training set
        self.estimator_choice = None
        if cfg.estimator == "auto":
            from . import auto  # (imported here: `python -m tuning.auto` runs it as a script)

            cfg, self.estimator_choice = auto.resolve(cfg, objective, train, objective.reparam.init(),
                                                      cfg.batch_for(train.size))
        self.batch_size = cfg.batch_for(train.size)
        has_barrier = getattr(getattr(objective, "cfg", None), "w_radius", 0.0) > 0  # (test objectives have none)
        if self.batch_size == train.size and has_barrier and objective.barrier_rows is None:
            # every step's batch is the training set in its order: the barrier linearises each world once
            objective = dataclasses.replace(objective, barrier_rows=distinct_worlds(train))
        self.obj, self.train, self.cfg, self.seed = objective, train, cfg, seed
        self.violation = violation
        self._violations: dict = {}  # memo: z (as bytes) -> violation; a pure function of z, so resume stays exact
        self.opt = make_optimizer(cfg)
        self.eval_fn = eval_fn
        self.n_traces = 0
        self.fault_steps = set(cfg.inject_nan_at)  # fault injection: steps whose loss becomes NaN
        # Offsets are passed at every step whenever smoothing is configured (zeros at sigma = 0), so
        # the step never retraces; without smoothing none are drawn.
        self.smooth = cfg.smooth
        opt = self.opt

        def step(z, opt_state, sc, boundary, poison, step_scale, dz, sigma):
            self.n_traces += 1
            forward = uses_forward_mode(cfg, count_scalars(z))
            loss, per, g, info = estimators.estimate(cfg, objective, z, sc, boundary, dz, sigma, forward)
            loss = loss + poison
            ok = jnp.isfinite(loss) & _tree_finite(g)
            g = jax.tree_util.tree_map(lambda a: jnp.where(ok, a, jnp.nan), g)
            gnorm = {k: jnp.sqrt(jnp.sum(jnp.square(v))) for k, v in g.items()}
            total = jnp.sqrt(sum(jnp.sum(jnp.square(v)) for v in g.values()))
            updates, opt_state = opt.update(g, opt_state, z)
            updates = jax.tree_util.tree_map(lambda u: step_scale * u, updates)
            z_new = optax.apply_updates(z, updates)
            if cfg.guard:
                cand = estimators.candidate_loss(cfg, objective, z_new, sc, boundary, dz)
                accept = jnp.isfinite(cand) & (cand <= loss + cfg.guard_tol * jnp.abs(loss))
            else:
                cand, accept = loss, jnp.asarray(True)
            # apply_if_finite already zeroes a non-finite update; the select keeps z bit-identical.
            move = ok & accept
            z_new = jax.tree_util.tree_map(lambda a, b: jnp.where(move, a, b), z_new, z)
            return z_new, opt_state, loss, per, gnorm, ok, accept, cand, total, info

        self._core = step
        self._step = jax.jit(step)
        self._draw = jax.jit(self.draw)

    def violation_at(self, z: dict) -> float:
        """``violation(z)``, computed once per point."""
        key = tuple((k, np.asarray(v).tobytes()) for k, v in sorted(z.items()))
        if key not in self._violations:
            self._violations[key] = float(self.violation(z))
        return self._violations[key]

    # -- state -------------------------------------------------------------
    def init(self, z0: dict, seed: int | None = None) -> TuneState:
        z0 = {k: jnp.asarray(v) for k, v in z0.items()}
        key = jax.random.PRNGKey(self.seed if seed is None else seed)
        return TuneState(z0, self.opt.init(z0), key, 0, z0, math.inf, 0, 0, [], float(self.cfg.guard_scale))

    def batch(self, key, train: Scenarios | None = None) -> Scenarios:
        sc = self.train if train is None else train
        k_sel, k_noise = jax.random.split(key)
        if self.batch_size < sc.size:
            idx = jax.random.choice(k_sel, sc.size, (self.batch_size,), replace=False)
            sc = sc.take(idx)
        if self.cfg.resample_noise:
            sc = sc.with_keys(k_noise)
        return sc

    def batch_stream(self):
        """The draws of this tuner's steps as a function ``generation -> Scenarios`` for the baseline:
        generation ``g`` gets the batch (scenarios and noise) step ``g`` draws from the run's seed. Call it
        in order ``0, 1, ...`` (it keeps the key)."""
        stream = {"key": jax.random.PRNGKey(self.seed)}

        def batch_fn(g: int) -> Scenarios:
            stream["key"], sub = jax.random.split(stream["key"])
            return self.batch(sub)

        return batch_fn

    def draw(self, key, z: dict, train: Scenarios, sigma) -> tuple:
        """The random inputs of one step, a pure function of its key: ``(next key, scenario batch,
        smoothing offsets or None)`` (jitted as :attr:`_draw`; vmapped over problems by
        :class:`BatchedTuner`)."""
        key, sub = jax.random.split(key)
        sc = self.batch(sub, train)
        # Smoothing offsets from a key of their own (fold_in), so that runs without smoothing keep
        # exactly the scenario and noise draws they had before smoothing existed.
        dz = estimators.offsets(self.cfg, jax.random.fold_in(sub, 7), z, sc.size, sigma) if self.smooth else None
        return key, sc, dz

    def schedule(self, st: TuneState) -> tuple:
        """The host-side inputs of step ``st.iteration``: ``(boundary, poison, step scale, sigma)`` as
        arrays, and ``meta``."""
        it = st.iteration
        b, sigma = boundary_at(self.cfg, it), smoothing_at(self.cfg, it)
        poison = math.nan if it in self.fault_steps else 0.0
        dtype = jnp.result_type(float)
        arrays = tuple(np.asarray(v, dtype) for v in (b, poison, st.step_scale, sigma))
        return arrays, {"boundary": b, "sigma": sigma, "n": self.batch_size}

    def inputs(self, st: TuneState, train: Scenarios | None = None) -> tuple:
        """The arrays of one step (batch, boundary, offsets, ...) and the next key: ``(args, key, meta)``."""
        (b, poison, scale, sigma), meta = self.schedule(st)
        key, sc, dz = self._draw(st.key, st.z, self.train if train is None else train, sigma)
        return (st.z, st.opt_state, sc, b, poison, scale, dz, sigma), key, meta

    def post(self, st: TuneState, out: tuple, key, meta: dict, wall: float, certify: bool = True) -> TuneState:
        """The next state from one step's outputs (host side: guard scale, certificate, history)."""
        z, opt_state, loss, per, gnorm, ok, accept, cand, total, info = out
        it = st.iteration
        loss = float(loss)
        ok, accept = bool(ok), bool(accept)
        certified = None
        if certify and self.cfg.guard and ok and accept and self.violation is not None:
            v_new = self.violation_at(z)
            certified = v_new == 0
            if not certified and not v_new < self.violation_at(st.z):
                accept, z = False, st.z
        scale = st.step_scale
        if self.cfg.guard and ok:
            scale = min(self.cfg.guard_scale, scale * self.cfg.guard_grow) if accept else scale * self.cfg.guard_shrink
        n_sims = self.cfg.sims_per_step(meta["n"])
        s = summarize(per)
        total = float(total)
        fin = lambda v: float(v) if math.isfinite(float(v)) else None  # NaN never reaches the history
        rec = {
            "iteration": it,
            "loss": loss if ok else None,
            "skipped": not ok,
            "boundary": meta["boundary"],
            "smoothing": meta["sigma"],
            "lr": float(lr_schedule(self.cfg)(it)),
            "rmse": s["rmse_mean"],
            "maxae": s["maxae_mean"],
            "maxae_worst": s["maxae_worst"],
            "diverged": s["diverged"],
            "grad_norm": {k: fin(v) for k, v in gnorm.items()},
            "grad_norm_total": fin(total),
            "clipped": bool(ok and total > self.cfg.clip_norm),
            "sims": st.sims + n_sims,
            "accepted": accept if self.cfg.guard else None,
            "certified": certified,
            "loss_candidate": float(cand) if (self.cfg.guard and math.isfinite(float(cand))) else None,
            "step_scale": st.step_scale,
            "wall_s": wall,
            "values": {k: np.asarray(v).tolist() for k, v in self.obj.reparam.values(st.z).items()
                       if np.size(v) == 1},
        }
        if self.cfg.estimator == "alpha_order":
            rec["alpha"], rec["fallback"] = float(info["alpha"]), float(info["fallback"])
        if self.cfg.estimator == "trimmed":
            rec["trimmed"] = float(info["trimmed"])
        best_z, best_loss = st.best_z, st.best_loss
        if ok and loss < best_loss:
            best_z, best_loss = st.z, loss
        if self.eval_fn is not None and self.cfg.eval_every and (it % self.cfg.eval_every == 0):
            rec["eval_exact"] = float(self.eval_fn(st.z))
        return TuneState(z, opt_state, key, it + 1, best_z, best_loss, st.n_skipped + (not ok),
                         st.sims + n_sims, st.history + [rec], scale)

    def step(self, st: TuneState) -> TuneState:
        args, key, meta = self.inputs(st)
        t0 = time.perf_counter()
        out = jax.block_until_ready(self._step(*args))
        return self.post(st, out, key, meta, time.perf_counter() - t0)

    def finish_eval(self, st: TuneState) -> TuneState:
        """The exact-sign objective at the final point (closes the monitoring curve)."""
        if self.eval_fn is None or not st.history:
            return st
        rec = dict(st.history[-1])
        rec["eval_exact_final"] = float(self.eval_fn(st.z))
        return st._replace(history=st.history[:-1] + [rec])

    def run(self, st: TuneState, *, checkpoint_path: str | os.PathLike | None = None, every: int = 10,
            fingerprint: str = "", progress: bool = True, stop_after: int | None = None) -> TuneState:
        """Run until ``cfg.iterations`` (or ``stop_after`` more steps, for tests of interruption)."""
        from tqdm import tqdm

        bar = tqdm(total=self.cfg.iterations, initial=st.iteration, disable=not progress, desc="tune",
                   dynamic_ncols=True)
        done = 0
        while st.iteration < self.cfg.iterations and (stop_after is None or done < stop_after):
            st = self.step(st)
            done += 1
            r = st.history[-1]
            loss_s = "nan(skipped)" if r["loss"] is None else f"{r['loss']:.4g}"
            bar.set_postfix_str(
                f"it={r['iteration']} loss={loss_s} rmse={1e3 * r['rmse']:.3f}mN "
                f"maxae={1e3 * r['maxae']:.3f}mN skipped={st.n_skipped}")
            bar.update(1)
            if checkpoint_path is not None and (st.iteration % every == 0 or st.iteration == self.cfg.iterations):
                save_checkpoint(checkpoint_path, st, fingerprint)
        bar.close()
        return st


class BatchedTuner:
    """``N`` independent problems tuned at once: the tuner's jitted step ``vmap``-ped over problems.

    Each problem has its own training batch (equal sizes), start point, PRNG stream, optimizer
    state, guard step scale and history; the random inputs of each problem's step are drawn by
    :meth:`Tuner.draw`, vmapped, as a single run draws them, so a problem tuned in a batch follows the
    path it follows alone, to rounding (tested). The stability certificate of the guard is not
    applied inside the batch (certify the results afterwards); the loss guard is. The batch of
    problems is split over ``jax.devices()`` (:func:`jaxforce.batch.shard_runs`), so a map that
    runs with one XLA host device per core tunes on every core.
    """

    def __init__(self, tuner: Tuner, trains: list[Scenarios]):
        sizes = {t.size for t in trains}
        if len(sizes) != 1:
            raise ParameterError(f"tune_batched: every problem needs the same number of scenarios; got {sorted(sizes)}")
        rows = getattr(tuner.obj, "barrier_rows", None)
        if rows is not None and any(not set(distinct_worlds(t)) <= set(rows) for t in trains):
            raise ParameterError("tune_batched: the problems' worlds are laid out differently (the barrier's "
                                 "rows of the first problem miss a world of another); allowed: problems of the "
                                 "same layout (e.g. one membrane each)")
        self.tuner, self.trains = tuner, list(trains)
        # split over jax.devices() by the batch runner (jaxforce.batch.shard_runs), padded to a multiple
        self.mesh = batch_mesh()
        self._step = shard_runs(tuner._core, (0, 0, 0, None, None, 0, 0, None), group=0, mesh=self.mesh)
        # every problem's random inputs in one call: the single run's draw, vmapped (the same values)
        self._draws = jax.jit(jax.vmap(tuner.draw, in_axes=(0, 0, 0, None)))
        self._trains = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *self.trains)

    def init(self, z0s: list[dict], seeds: list[int]) -> list[TuneState]:
        return [self.tuner.init(z, seed) for z, seed in zip(z0s, seeds)]

    def step(self, states: list[TuneState]) -> list[TuneState]:
        tu = self.tuner
        (b, poison, _, sigma), meta = tu.schedule(states[0])  # the schedule is the same for every problem
        stack = lambda xs: jax.tree_util.tree_map(lambda *a: np.stack(a), *xs)
        z, opt_state = stack([st.z for st in states]), stack([st.opt_state for st in states])
        keys, sc, dz = self._draws(stack([st.key for st in states]), z, self._trains, sigma)
        scale = np.asarray([st.step_scale for st in states], b.dtype)
        batched, _ = pad_batch((z, opt_state, sc, scale, dz), self.mesh.size)
        args = batched[:3] + (b, poison) + batched[3:] + (sigma,)
        t0 = time.perf_counter()
        # one host copy of the whole batch's outputs (cheap to index per problem, and the next step's
        # inputs then carry no device sharding, so the step compiles once)
        out = jax.device_get(self._step(*args))
        keys = np.asarray(keys)
        wall = (time.perf_counter() - t0) / len(states)
        return [tu.post(st, jax.tree_util.tree_map(lambda a, i=i: a[i], out), keys[i], meta, wall, certify=False)
                for i, st in enumerate(states)]

    def run(self, states: list[TuneState], progress: bool = False) -> list[TuneState]:
        from tqdm import tqdm

        bar = tqdm(total=self.tuner.cfg.iterations, initial=states[0].iteration, disable=not progress,
                   desc=f"tune x{len(states)}", dynamic_ncols=True)
        while states[0].iteration < self.tuner.cfg.iterations:
            states = self.step(states)
            bar.update(1)
        bar.close()
        return states


# -- checkpoints ---------------------------------------------------------------
def run_record(config: dict) -> dict:
    """The entries of a tune config (:meth:`tuning.config.TuneConfig.as_dict`) that change the trajectory
    of the run: the config of its run folder (:func:`jaxforce.rundir.prepare`) and of its checkpoint."""
    # the baseline does not change the gradient tuner's trajectory (a run with --no-baseline resumes either way)
    rec = {k: v for k, v in config.items() if k not in ("out_dir", "checkpoint_every", "name", "baseline")}
    opt = rec.get("optimizer")
    if isinstance(opt, dict) and opt.get("guard_scale") == 1.0:  # the default: left out, so folders from
        rec["optimizer"] = {k: v for k, v in opt.items() if k != "guard_scale"}  # before it resume
    return rec


def fingerprint(config: dict) -> str:
    """The run folder's config fingerprint (:func:`jaxforce.rundir.fingerprint` of :func:`run_record`)."""
    from jaxforce import rundir

    return rundir.fingerprint(run_record(config))


def save_checkpoint(path: str | os.PathLike, st: TuneState, fp: str) -> None:
    """Write ``st`` atomically (temp file in the same folder, fsync, ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for k, v in st.z.items():
        arrays[f"z/{k}"] = np.asarray(v)
    for k, v in st.best_z.items():
        arrays[f"best_z/{k}"] = np.asarray(v)
    for i, leaf in enumerate(jax.tree_util.tree_leaves(st.opt_state)):
        arrays[f"opt/{i}"] = np.asarray(leaf)
    arrays["key"] = np.asarray(jax.random.key_data(st.key) if jnp.issubdtype(st.key.dtype, jax.dtypes.prng_key)
                               else st.key)
    meta = {"iteration": st.iteration, "best_loss": st.best_loss if math.isfinite(st.best_loss) else None,
            "n_skipped": st.n_skipped, "sims": st.sims, "fingerprint": fp, "history": st.history,
            "step_scale": st.step_scale}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    atomic_savez(path, **arrays)


def load_checkpoint(path: str | os.PathLike, tuner: Tuner, z0: dict, fp: str) -> TuneState:
    """Read a checkpoint written by :func:`save_checkpoint` for the same config (fingerprint)."""
    path = Path(path)
    try:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as exc:
        raise ParameterError(f"checkpoint {str(path)!r} cannot be read: {exc}") from None
    meta = json.loads(arrays["meta"].tobytes().decode())
    if meta["fingerprint"] != fp:
        raise ParameterError(
            f"checkpoint {str(path)!r} was written by a different config (fingerprint {meta['fingerprint']} != {fp}); "
            "use another --out folder or drop --resume")
    dtype = jnp.result_type(float)
    z = {k: jnp.asarray(arrays[f"z/{k}"], dtype) for k in z0}
    best_z = {k: jnp.asarray(arrays[f"best_z/{k}"], dtype) for k in z0}
    template = tuner.opt.init(z)
    leaves, treedef = jax.tree_util.tree_flatten(template)
    restored = [jnp.asarray(arrays[f"opt/{i}"], dtype=l.dtype) for i, l in enumerate(leaves)]
    opt_state = jax.tree_util.tree_unflatten(treedef, restored)
    key = jnp.asarray(arrays["key"], dtype=jnp.uint32)
    best = meta["best_loss"]
    return TuneState(z, opt_state, key, int(meta["iteration"]), best_z, math.inf if best is None else best,
                     int(meta["n_skipped"]), int(meta["sims"]), meta["history"], float(meta["step_scale"]))
