"""The tuning objective: a batch of scenarios simulated with :func:`jaxforce.batch.vmap_runs`, reduced to one scalar.

A scenario is (reference frequency, membrane, plant variation, noise seed).
Batches are :class:`Scenarios` pytrees of equal-length arrays, so a new batch
(another minibatch, the held-out set of the same size, fresh noise) reuses the
compiled function. Each scenario runs
``jaxforce.simulate(..., options=SimOptions(record=False, checkpoint=...))``
and its metrics come from :func:`jaxforce.from_accumulators`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import jaxforce
from jaxforce import SimOptions
from jaxforce.batch import vmap_runs  # the project's one batch runner (a drop-in for jax.vmap over runs)
from jaxforce.simulate import initial_state

from .config import ObjectiveConfig, ScenarioConfig
from .reparam import Reparam, leaf_paths

MN = 1e3  # force terms of the loss are in mN


class Scenarios(NamedTuple):
    """A batch of scenarios, each field of shape ``(N,)`` (``key``: ``(N, 2)`` uint32)."""

    freq: Any  # Hz
    lam: Any  # N/m^nu
    gamma: Any  # N s/m^(nu+1)
    nu: Any  # -
    b_scale: Any  # factor on plant b
    m_scale: Any  # factor on plant m
    key: Any  # noise PRNG keys
    seed: Any  # the integer seeds (for grouping in reports)
    membrane_id: Any  # index into the membrane list (for grouping)

    @property
    def size(self) -> int:
        return int(np.shape(self.freq)[0])

    def take(self, idx) -> Scenarios:
        return Scenarios(*(jnp.asarray(a)[idx] for a in self))

    def with_keys(self, key) -> Scenarios:
        """Fresh noise: one key per scenario folded from ``key`` and the scenario's seed."""
        keys = jax.vmap(lambda s: jax.random.fold_in(key, s))(jnp.asarray(self.seed))
        return self._replace(key=keys)


class Membranes(NamedTuple):
    names: list
    lam: np.ndarray
    gamma: np.ndarray
    nu: np.ndarray


def sample_membranes(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(lam, gamma, nu)``, each ``(n,)``: ``n`` membranes drawn from :data:`jaxforce.world.TISSUE_BOX`
    (nu U[1.2, 1.9], lambda log-U[5e3, 1e5] N/m^nu, a_hc U[5, 100] s/m, gamma = 1.5 a_hc lambda)."""
    from jaxforce.world import TISSUE_BOX, gamma_from_a_hc

    rng = np.random.default_rng(np.random.SeedSequence([seed, 7919]))

    def draw(path):
        lo, hi, log = TISSUE_BOX[path]
        return np.exp(rng.uniform(np.log(lo), np.log(hi), n)) if log else rng.uniform(lo, hi, n)

    nu, lam, a_hc = draw("membrane.nu"), draw("membrane.lam"), draw("membrane.a_hc")
    return lam, gamma_from_a_hc(a_hc, lam), nu


def membranes_of(sc: ScenarioConfig) -> Membranes:
    names, lam, gamma, nu = [], [], [], []
    for m in sc.membranes:
        mem = jaxforce.membrane(m)
        names.append(m)
        lam.append(float(mem.lam))
        gamma.append(float(mem.gamma))
        nu.append(float(mem.nu))
    if sc.n_sampled:
        l, g, n = sample_membranes(sc.n_sampled, sc.membrane_seed)
        for i in range(sc.n_sampled):
            names.append(f"sampled{sc.membrane_seed}_{i} (nu={n[i]:.2f}, lam={l[i]:.3g}, gamma={g[i]:.3g})")
        lam += list(l)
        gamma += list(g)
        nu += list(n)
    lam = np.concatenate([np.ravel(np.asarray(v, float)) for v in lam]) if lam else np.zeros(0)
    gamma = np.concatenate([np.ravel(np.asarray(v, float)) for v in gamma]) if gamma else np.zeros(0)
    nu = np.concatenate([np.ravel(np.asarray(v, float)) for v in nu]) if nu else np.zeros(0)
    return Membranes(names, lam, gamma, nu)


def _plant_variations(sc: ScenarioConfig) -> list[tuple[float, float]]:
    if len(sc.b_scale) == len(sc.m_scale) and len(sc.b_scale) > 1:
        return list(zip(sc.b_scale, sc.m_scale))
    return [(b, m) for b in sc.b_scale for m in sc.m_scale]


def build_scenarios(sc: ScenarioConfig) -> tuple[Scenarios, Membranes]:
    """The product freqs x membranes x plant variations x seeds, as one :class:`Scenarios` batch."""
    mems = membranes_of(sc)
    rows = []
    for fi in sc.freqs:
        for mi in range(len(mems.names)):
            for b, m in _plant_variations(sc):
                for s in sc.seeds:
                    rows.append((fi, mems.lam[mi], mems.gamma[mi], mems.nu[mi], b, m, s, mi))
    a = np.array(rows, dtype=float)
    dtype = jnp.result_type(float)
    seeds = a[:, 6].astype(np.int64)
    keys = jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])
    col = lambda i: jnp.asarray(a[:, i], dtype=dtype)
    return Scenarios(col(0), col(1), col(2), col(3), col(4), col(5), keys,
                     jnp.asarray(seeds, jnp.int32), jnp.asarray(a[:, 7].astype(np.int32))), mems


class PerScenario(NamedTuple):
    """Per-scenario outputs of the objective (each ``(N,)``)."""

    J: Any  # loss term of the scenario (after the divergence penalty)
    rmse: Any  # N
    maxae: Any  # N, the true running max
    maxae_s: Any  # N, the value used in the loss (= maxae for "hard")
    max_F: Any  # N
    tv_u: Any  # V
    effort: Any  # mean |u_n| over the effort window, V
    code: Any  # status code (jaxforce.STATUS_NAMES): 0 ok, diverged codes get the penalty, diagnoses keep J


def has_boundary(params: Any) -> bool:
    return "smc.boundary" in leaf_paths(params)


@dataclasses.dataclass(frozen=True)
class Objective:
    """``loss(z, scenarios, boundary) -> (scalar, PerScenario)``, jit/vmap/grad-able.

    Attributes:
      controller: the controller object (kept identical so nothing retraces).
      reparam: z <-> parameters.
      world: base world (its membrane/plant are replaced per scenario).
      cfg: loss terms and aggregation.
      n_steps: control steps per scenario (static).
      checkpoint: ``jax.checkpoint`` the simulator step (memory for reverse mode).
      radius_max: the certificate's margin (``OptimizerConfig.radius_max``), where the barrier
        ``cfg.w_radius`` centres (dimensionless).
      barrier_rows: positions in the batch of one scenario per distinct world
        (:func:`distinct_worlds`), for batches laid out like the one they were taken from; the
        barrier then linearises each world once instead of once per scenario (same value: the
        radius depends on the world only). ``None``: every scenario of the batch.
    """

    controller: Any
    reparam: Reparam
    world: Any
    cfg: ObjectiveConfig
    n_steps: int
    checkpoint: bool = True
    radius_max: float = 1.0
    barrier_rows: tuple | None = None

    @property
    def options(self) -> SimOptions:
        return SimOptions(record=self.cfg.maxae == "pnorm", checkpoint=self.checkpoint)

    def params_at(self, z: dict, boundary) -> Any:
        p = self.reparam.to_params(z)
        if has_boundary(p):
            p = self.reparam.with_leaf(p, "smc.boundary", jnp.asarray(boundary, dtype=jnp.result_type(float)))
        return p

    def one(self, params: Any, sc: Scenarios) -> PerScenario:
        """One scenario (vmapped over ``sc``)."""
        w = self.world
        world = scenario_world(w, sc)
        ref = jaxforce.sinusoid(1.0).replace(freq=sc.freq)
        r = jaxforce.simulate(self.controller, params, world, ref, sc.key, n_steps=self.n_steps,
                              options=self.options, allow_unstable=True)
        return self.per_scenario(r.acc, r.status.code, r.traj)

    def per_scenario(self, acc, code, traj) -> PerScenario:
        """:class:`PerScenario` of one run from its accumulators, status code and (``pnorm`` only) trajectory."""
        m = jaxforce.from_accumulators(acc)
        c = self.cfg
        if c.maxae == "pnorm":
            e = jnp.abs(traj.F_d - traj.F)
            scale = jax.lax.stop_gradient(jnp.max(e)) + 1e-12  # keeps e^p well scaled
            maxae_s = scale * jnp.mean((e / scale) ** c.p) ** (1.0 / c.p)
        else:
            maxae_s = m.maxae
        n_eff = jnp.maximum(acc.n_effort, 1.0)
        effort = (m.effort_nn + m.effort_s) / n_eff
        duration = self.n_steps * self.world.Ts
        J = MN * (c.w_rmse * m.rmse + c.w_maxae * maxae_s + c.w_overshoot * jax.nn.relu(m.max_F - c.F_limit))
        J = J + c.w_effort * effort + c.w_tv * m.tv_u / duration
        ok = ~jaxforce.is_diverged(code)  # a diagnosed run (limit cycle, ...) has complete metrics
        J = jnp.where(ok & jnp.isfinite(J), J, c.diverged_penalty)
        return PerScenario(J, m.rmse, m.maxae, maxae_s, m.max_F, m.tv_u, effort, code)

    # -- the windowed (multiple-shooting) form of the same objective: tuning.estimators "windowed" ----------
    def _setup(self, sc: Scenarios) -> tuple[Any, Any, Any]:
        """``(world, reference, noise)`` of one scenario, the noise ``(n_steps,)`` as ``simulate`` draws it."""
        world = scenario_world(self.world, sc)
        ref = jaxforce.sinusoid(1.0).replace(freq=sc.freq)
        noise = jax.random.normal(sc.key, (self.n_steps,), dtype=jnp.result_type(float))
        return world, ref, noise

    def window_starts(self, params: Any, sc: Scenarios, windows: int) -> jaxforce.LoopState:
        """The closed-loop states at the starts of ``windows`` equal windows of one scenario's run at ``params``.

        One forward run of the first ``n_steps - W`` steps (``W = n_steps / windows`` control steps),
        in segments of ``W`` steps continued from each other (``jaxforce.simulate(init=...)``), no
        trajectory recorded, no checkpointing. Returns a :class:`jaxforce.LoopState` with leading axis
        ``windows``: entry ``j`` is the state at step ``j W`` (entry 0: the state at rest). Wrap it in
        ``jax.lax.stop_gradient`` to use the states as fixed initial conditions.
        """
        from .config import window_length

        W = window_length(self.n_steps, windows)
        world, ref, noise = self._setup(sc)
        s0 = initial_state(self.controller, params, world)
        lead = lambda a: jnp.asarray(a)[None]
        if windows == 1:
            return jax.tree_util.tree_map(lead, s0)
        opts = SimOptions(record=False, checkpoint=False)

        def seg(st, _):
            r = jaxforce.simulate(self.controller, params, world, ref, n_steps=W, options=opts, allow_unstable=True,
                                  init=st, horizon=self.n_steps, noise=noise)
            return r.final, r.final

        _, later = jax.lax.scan(seg, s0, None, length=windows - 1)
        return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([lead(a), b]), s0, later)

    def one_windowed(self, params: Any, sc: Scenarios, starts: jaxforce.LoopState) -> PerScenario:
        """One scenario's :class:`PerScenario` from K windows, each simulated from its saved start state.

        ``starts``: :meth:`window_starts` (leading axis K). The K windows of ``W = n_steps / K`` steps run
        batched (``jax.vmap``) from ``starts`` with their sums restarted
        (:func:`jaxforce.simulate.restart_sums`); their accumulators are merged
        (:func:`jaxforce.simulate.merge_segments`): the sums of squared errors add over windows, so the
        RMSE is the whole run's, ``sqrt(sum_j S_j / sum_j n_j)``; MaxAE and max F are the max of the
        windows' maxima; the status is the last window's (the detectors' state is carried over). With
        starts from the same parameters the value equals :meth:`one`'s to rounding; only the derivative
        differs: nothing flows from a window into the next window's initial state.

        One exception keeps the windows exact where the run is not chaotic: the part of the controller
        state that ``controller.init`` derives from the parameters (the feedback's Lyapunov matrices
        ``P`` and ``PB = P B`` of the error model, functions of mu, alpha, beta that stay constant over a
        run) must follow the parameters in every window. Each start's controller state is therefore
        ``c_j + init(p) - stop_gradient(init(p))``: the saved value ``c_j`` (exactly), with the
        derivative of ``init``. For a constant leaf that is the pathwise derivative; for an adaptive
        leaf with a parameter-dependent initial value (``smc.rho0``) it is the sensitivity of an
        undamped integrator to its initial value; leaves initialised to zero get none. Window 0 then
        starts from exactly the state at rest of :meth:`one` (``windows = 1`` is the pathwise gradient).
        """
        from jaxforce.simulate import merge_segments, restart_sums

        K = int(np.shape(starts.k)[0])
        W = self.n_steps // K
        world, ref, noise = self._setup(sc)
        c0 = self.controller.init(params)
        ctrl = jax.tree_util.tree_map(lambda c, i: c + (i - jax.lax.stop_gradient(i)), starts.ctrl,
                                      jax.tree_util.tree_map(lambda i: jnp.broadcast_to(i, (K,) + jnp.shape(i)), c0))
        st = restart_sums(starts._replace(ctrl=ctrl))

        def window(s):
            return jaxforce.simulate(self.controller, params, world, ref, n_steps=W, options=self.options,
                                     allow_unstable=True, init=s, horizon=self.n_steps, noise=noise)

        r = jax.vmap(window)(st)
        acc = merge_segments(st, r.acc)
        traj = None if r.traj is None else jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:]), r.traj)
        return self.per_scenario(acc, r.status.code[-1], traj)

    def radii(self, params: Any, sc: Scenarios) -> Any:
        """The certificate of each scenario: sampled-loop spectral radii ``(N, len(cfg.radius_forces))``
        of the linearised loop (:func:`jaxforce.loop_radii`) in the scenario's world, at each operating force."""
        forces = jnp.asarray(self.cfg.radius_forces, dtype=jnp.result_type(float))
        worlds = jax.vmap(lambda s: scenario_world(self.world, s))(sc)
        return jaxforce.loop_radii(self.controller, params, worlds, forces)

    def barrier(self, params: Any, sc: Scenarios) -> Any:
        """``w_radius`` times :func:`jaxforce.radius_barrier` of the worst radius over the batch's scenarios
        and forces (0 when off): the certificate fails on the worst world, so that one is pushed down
        (a mean over worlds would let one unstable world in a hundred cost almost nothing)."""
        c = self.cfg
        if c.w_radius <= 0:
            return jnp.zeros((), jnp.result_type(float))
        if self.barrier_rows is not None:
            sc = sc.take(np.asarray(self.barrier_rows))
        return c.w_radius * jaxforce.radius_barrier(jnp.max(self.radii(params, sc)), self.radius_max, c.radius_width)

    def aggregate(self, J):
        c = self.cfg
        if c.aggregate == "mean":
            return jnp.mean(J)
        if c.aggregate == "worst":
            return jnp.max(J)
        k = max(1, math.ceil(c.cvar_alpha * J.shape[0]))
        return jnp.mean(jax.lax.top_k(J, k)[0])

    def scenario_loss(self, J):
        """The per-scenario transform before aggregation (``log``: a geometric-mean objective;
        ``hinge``: a pass-count surrogate, see :class:`tuning.config.ObjectiveConfig`)."""
        if self.cfg.transform == "log":
            return jnp.log(J)
        if self.cfg.transform == "hinge":
            return jnp.log1p(jax.nn.relu(J - self.cfg.hinge_mN))
        return J

    def loss(self, z: dict, sc: Scenarios, boundary, dz: dict | None = None) -> tuple[Any, PerScenario]:
        """The aggregated objective at ``z``; with ``dz`` (a leading scenario axis on every leaf),
        scenario ``i`` runs at ``z + dz[i]`` (randomised smoothing, see :meth:`loss_and_grad`)."""
        if dz is None:
            params = self.params_at(z, boundary)
            per = vmap_runs(lambda s: self.one(params, s))(sc)
        else:
            per = vmap_runs(lambda d, s: self.one(self.params_at(_shift(z, d), boundary), s))(dz, sc)
        return self.aggregate(self.scenario_loss(per.J)) + self.barrier(self.params_at(z, boundary), sc), per

    def loss_and_grad(self, z: dict, sc: Scenarios, boundary, clip, dz: dict | None = None, forward: bool = False
                      ) -> tuple[Any, PerScenario, dict]:
        """Loss and its ``z``-gradient with each scenario's gradient clipped to norm ``clip`` (<= 0: no clip).

        Per-scenario gradients come from ``vmap(grad)`` (one batched backward
        pass, the same cost as the gradient of the sum); the aggregation
        weights ``dL/dJ_i`` (mean: 1/N; worst/CVaR: the selected scenarios)
        combine the clipped gradients. Clipping bounds the influence of a
        scenario whose loop oscillates (contact loss, sign switching), where the
        pathwise derivative is large and unreliable.

        ``dz`` (same leaves as ``z`` with a leading scenario axis): scenario
        ``i`` is evaluated and differentiated at ``z + dz[i]``. With
        ``dz ~ N(0, sigma^2)`` the loss and gradient are unbiased estimates of
        the Gaussian-smoothed objective ``E[L(z + sigma eps)]`` and of its
        gradient (randomised smoothing): where the exact objective is rough on
        a scale below ``sigma`` (chattering, contact loss), the smoothed one
        still has a useful descent direction.

        ``forward``: per-scenario gradients by forward mode (:func:`value_and_grad`).
        """
        def one_loss(z_, d, s):
            params = self.params_at(_shift(z_, d), boundary)
            per = self.one(params, s)
            return self.scenario_loss(per.J), per

        # scenarios first: vmap_runs sizes the batch from its first batched argument (dz may be None)
        (Ji, per), gi = vmap_runs(lambda s, d, z_: value_and_grad(lambda y: one_loss(y, d, s), forward)(z_),
                                  in_axes=(0, 0, None))(sc, dz, z)
        loss, w = jax.value_and_grad(self.aggregate)(Ji)
        norms = jnp.sqrt(sum(jnp.sum(jnp.square(v).reshape(v.shape[0], -1), axis=1) for v in gi.values()))
        safe = jnp.where(norms > 0, norms, 1.0)
        scale = jnp.where((clip > 0) & (norms > clip), clip / safe, 1.0)
        g = {k: jnp.tensordot(w * scale, v, axes=1) for k, v in gi.items()}
        if self.cfg.w_radius > 0:  # the certificate's barrier, at z itself (not smoothed, not clipped)
            (lb, _), gb = value_and_grad(lambda y: (self.barrier(self.params_at(y, boundary), sc), None), forward)(z)
            loss, g = loss + lb, {k: v + gb[k] for k, v in g.items()}
        return loss, per, g

    def loss_params(self, params: Any, sc: Scenarios) -> tuple[Any, PerScenario]:
        """The same objective for fixed parameters (e.g. the shipped defaults)."""
        per = vmap_runs(lambda s: self.one(params, s))(sc)
        return self.aggregate(self.scenario_loss(per.J)) + self.barrier(params, sc), per


def distinct_worlds(sc: Scenarios) -> tuple[int, ...]:
    """Positions of the first scenario of each distinct world of a concrete batch (membrane ``lam``,
    ``gamma``, ``nu`` and plant ``b_scale``, ``m_scale``: what :func:`scenario_world` reads), ascending."""
    rows = np.stack([np.asarray(a, dtype=float) for a in (sc.lam, sc.gamma, sc.nu, sc.b_scale, sc.m_scale)], axis=1)
    _, first = np.unique(rows, axis=0, return_index=True)
    return tuple(int(i) for i in np.sort(first))


def scenario_world(world: Any, sc: Scenarios) -> Any:
    """The world of one scenario: ``world`` with the scenario's membrane (``lam``, ``gamma``, ``nu``)
    and its plant's ``b`` and ``m`` scaled by ``b_scale`` and ``m_scale``."""
    mem = world.membrane.replace(lam=sc.lam, gamma=sc.gamma, nu=sc.nu)
    plant = world.plant.replace(b=world.plant.b * sc.b_scale, m=world.plant.m * sc.m_scale)
    return world.replace(membrane=mem, plant=plant)


def value_and_grad(f: Callable, forward: bool = False) -> Callable:
    """``jax.value_and_grad(f, has_aux=True)``, or the same result by forward mode (``jax.jacfwd``, one
    tangent per scalar of the argument: cheaper than reverse mode through the simulation for a few
    tuned scalars; see ``OptimizerConfig.grad_mode``)."""
    if not forward:
        return jax.value_and_grad(f, has_aux=True)

    def with_value(z):
        v, aux = f(z)
        return v, (v, aux)

    def vg(z):
        jac, (v, aux) = jax.jacfwd(with_value, has_aux=True)(z)
        return (v, aux), jac

    return vg


def _shift(z: dict, dz: dict | None) -> dict:
    return z if dz is None else {k: v + dz[k] for k, v in z.items()}


def smoothing_offsets(key, z: dict, n: int, sigma: float) -> dict:
    """``n`` independent Gaussian offsets of ``z`` with std ``sigma`` (leading axis ``n``), one per scenario."""
    out = {}
    for i, (k, v) in enumerate(sorted(z.items())):
        e = jax.random.normal(jax.random.fold_in(key, i), (n,) + jnp.shape(v), jnp.result_type(v))
        out[k] = sigma * e
    return out


def make_objective(ctrl, reparam: Reparam, sc: ScenarioConfig, cfg: ObjectiveConfig, *, checkpoint: bool = True,
                   radius_max: float = 1.0) -> Objective:
    w = jaxforce.world(sc.world)
    n_steps = max(1, int(round(sc.duration / w.Ts)))
    return Objective(ctrl, reparam, w, cfg, n_steps, checkpoint, radius_max)


def summarize(per: PerScenario) -> dict:
    """Scalar summary of a batch (numpy): means and worst case, divergences."""
    f = lambda a: np.asarray(a, dtype=float)
    return {
        "J_mean": float(np.mean(f(per.J))),
        "rmse_mean": float(np.mean(f(per.rmse))),
        "maxae_mean": float(np.mean(f(per.maxae))),
        "maxae_worst": float(np.max(f(per.maxae))),
        "max_F": float(np.max(f(per.max_F))),
        "tv_u_mean": float(np.mean(f(per.tv_u))),
        "diverged": int(np.sum(jaxforce.is_diverged(np.asarray(per.code)))),
        "not_ok": int(np.sum(np.asarray(per.code) != 0)),
        "status_counts": {name: int(np.sum(np.asarray(per.code) == c)) for c, name in jaxforce.STATUS_NAMES.items()
                          if np.any(np.asarray(per.code) == c)},
    }
