"""The closed loop: one jitted ``lax.scan`` over control steps, RK4 substeps inside.

At every control step k (``t_k = k Ts``):

1. the card samples the force sensor (amplifier output + noise) and the encoder;
2. the controller computes ``u_k`` from those samples and the reference;
3. the drive applies ``q(u_{k-d})`` (``d`` = computational delay, 1 by default),
   held constant (zero-order hold) while the plant is integrated over ``Ts``
   with ``substeps`` RK4 steps.

Running sums for the metrics (:mod:`jaxforce.analysis.metrics`), for the
Theorem 1 check (:mod:`jaxforce.analysis.stability`) and for the status
detectors (:mod:`jaxforce.analysis.status`) are accumulated in the carry, so a
sweep needs no trajectory memory (``SimOptions(record=False)``). A per-run
:class:`Status` gives one code of :data:`STATUS_NAMES` and the step at which it
began: a divergence (non-finite state or ``|F|`` above ``force_limit``), after
which the plant state is frozen and the sums stop, so one bad run never poisons
a batch; or a diagnosis of a run that finished without controlling the force
(limit cycle, contact lost, drive saturated, large error; docs/statuses.md).

A run can start from a saved closed-loop state and hand back its last one
(:class:`LoopState`: ``simulate(..., init=state, horizon=T)`` and
``SimResult.final``): segments of a run, continued from each other, reproduce it
(the windowed, multiple-shooting gradient of ``tuning.estimators``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .analysis import status as status_mod
from .analysis.status import (  # noqa: F401  (re-exported: the status codes live with their detectors)
    BOUND,
    CONTACT_LOST,
    DIAGNOSED_CODES,
    DIVERGED_CODES,
    LARGE_ERROR,
    LIMIT_CYCLE,
    NONFINITE,
    OK,
    SATURATED,
    STATUS_NAMES,
    Diagnosis,
    StatusThresholds,
    is_diagnosed,
    is_diverged,
)
from .world import plant as plant_mod
from ._xla.hints import active as hints_active, loop_hints
from .world.contact import contact_force, static_exponent
from .controllers.base import Controller, Measurement, RefSample
from .world.drive import drive_output
from .reference import Reference, evaluate
from .world.sensors import amplifier_update, measure_force, measure_position
from .validation import ParameterError, _concrete, check_int, check_range
from .arguments import NUMERIC, check_controller, check_params, check_world, key_of, refuse, static_count
from .world.presets import World, check_start
from ._xla.flags import warn_if_slow_cpu_loops


class Status(NamedTuple):
    """Per-run status: ``code`` (int32, a key of :data:`STATUS_NAMES`) and ``step`` (int32, -1 if ok).

    Codes 1-2 (:func:`is_diverged`): the run diverged at ``step`` and stopped
    there. Codes 3-6 (:func:`is_diagnosed`): the run went to its end but
    ``limit_cycle`` / ``contact_lost`` / ``saturated`` / ``large_error``
    began at ``step`` (:mod:`jaxforce.analysis.status`).
    """

    code: Array
    step: Array


class Trajectory(NamedTuple):
    """Recorded signals, each of shape ``(n_steps,)`` (plus batch axes under vmap).

    Attributes:
      t: sample time, s.
      F_d: reference, N.
      F: true contact force, N.
      F_meas: measured force, N.
      x: true position, m.
      v: true velocity, m/s.
      u: commanded control signal ``u_k``, V.
      u_applied: signal applied over ``[t_k, t_k + Ts)`` (after the delay, before ``q``), V.
      u_F, u_NN, u_s: parts of ``u_k``, V.
      s: sliding variable ``e^T P B`` (mixed units: :class:`~jaxforce.controllers.base.ControlAux`).
      rho_hat: adaptive SMC gain, V.
      w_norm: RBFNN weight norm, V.
      V: ``e^T P e / 2`` (mixed units, as ``s``).
      e_norm: ``||[e_F, int e_F]||`` over the numbers in N and N s.
      u_n_star: ideal nonlinear input ``u_n*`` of eq. 12 from the true state, V.
    """

    t: Array
    F_d: Array
    F: Array
    F_meas: Array
    x: Array
    v: Array
    u: Array
    u_applied: Array
    u_F: Array
    u_NN: Array
    u_s: Array
    s: Array
    rho_hat: Array
    w_norm: Array
    V: Array
    e_norm: Array
    u_n_star: Array


class Accumulators(NamedTuple):
    """Running sums over the ok part of a run (see :mod:`jaxforce.metrics`)."""

    n: Array  # steps counted
    sum_e2: Array  # N^2
    sum_abs_e: Array  # N
    max_abs_e: Array  # N
    t_max_e: Array  # s, time of the first step where |e| reached max_abs_e (0 when e stays 0)
    max_F: Array  # N
    n_effort: Array  # steps inside the effort window
    effort_nn: Array  # sum |u_NN| over the effort window, V
    effort_s: Array  # sum |u_s| over the effort window, V
    tv_u: Array  # total variation of u, V
    u_prev: Array
    thm_cond: Array  # steps with rho_hat >= |u_n* - u_NN|
    thm_pairs: Array  # consecutive pairs whose first step met the condition
    thm_decr: Array  # ... of which V decreased
    cond_prev: Array
    V_prev: Array
    sum_t: Array  # for the least-squares trend of ||e|| over time
    sum_t2: Array
    sum_en: Array
    sum_ten: Array
    watch: status_mod.Watch  # the status detectors (jaxforce.analysis.status)


class SimResult(NamedTuple):
    """Output of :func:`simulate`.

    Attributes:
      traj: :class:`Trajectory` (``None`` with ``record=False``).
      acc: :class:`Accumulators` for metrics and the Theorem 1 check.
      status: :class:`Status`.
      plant_state: final plant state.
      ctrl_state: final controller state.
      diagnosis: :class:`~jaxforce.analysis.status.Diagnosis`, every status
        detector's own verdict (the status code picks one of them).
      final: :class:`LoopState` after the last step (pass it as ``init`` to continue the run).
    """

    traj: Trajectory | None
    acc: Accumulators
    status: Status
    plant_state: Any
    ctrl_state: Any
    diagnosis: Any = None
    final: Any = None


class LoopState(NamedTuple):
    """The closed loop between two control steps: everything the scan carries, and the next step's index.

    ``simulate(..., init=state)`` continues a run from it; :attr:`SimResult.final` is the state after
    the last step. A run of ``T`` steps in one call equals (to rounding) a run of the first ``T1``
    steps followed by a run of ``T - T1`` steps from its ``final``, accumulators and status included,
    when both calls are given the whole run's ``horizon = T`` (so that the reference, the noise and
    the status detectors' limits are those of the whole run; tested).

    Attributes:
      plant: plant state (:class:`jaxforce.world.plant.PlantState`: x, m; v, m/s) at ``t_k``.
      amp: force-amplifier output at ``t_k``, N.
      ctrl: controller state (the controller's own pytree: filters, adaptive gains, RBFNN weights).
      queue: ``(delay,)`` delay line of commanded inputs, V (oldest first).
      acc: :class:`Accumulators` over steps ``0 .. k-1``.
      status: divergence :class:`Status` so far (codes 0-2 only: the end-of-run diagnosis is not
        part of the state).
      k: int32 index of the next control step (``t_k = k Ts``).
    """

    plant: Any
    amp: Array
    ctrl: Any
    queue: Array
    acc: Accumulators
    status: Status
    k: Array


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """Static options of a simulation.

    Attributes:
      record: return the full :class:`Trajectory` (False: sums only, for sweeps).
      checkpoint: wrap the step in ``jax.checkpoint`` (less memory for ``grad``).
      unroll_substeps: unroll factor of the inner RK4 loop (1: a rolled loop).
      unroll: unroll factor of the outer scan.
      force_limit: ``|F|`` above this (N) marks the run as diverged.
      effort_window: control-effort sums cover ``t < effort_window`` s (paper: 5 s).
      status: thresholds of the status detectors
        (:class:`~jaxforce.analysis.status.StatusThresholds`, docs/statuses.md).
    """

    record: bool = True
    checkpoint: bool = False
    unroll_substeps: int = 1
    unroll: int = 1
    force_limit: float = 50.0
    effort_window: float = 5.0
    status: StatusThresholds = StatusThresholds()

    def __post_init__(self):
        check_int("SimOptions", "unroll_substeps", self.unroll_substeps, 1, 1000)
        check_int("SimOptions", "unroll", self.unroll, 1, 10000)
        check_range("SimOptions", "force_limit", self.force_limit, 0.0, lo_open=True)
        check_range("SimOptions", "effort_window", self.effort_window, 0.0)
        if not isinstance(self.status, StatusThresholds):
            raise ParameterError(f"SimOptions.status = {self.status!r} must be a StatusThresholds")


def n_steps_for(duration: float, world: World) -> int:
    """Number of control steps in ``duration`` seconds (at least one control period ``Ts``)."""
    check_range("simulate", "duration", duration, float(world.Ts), 1e5)
    return max(1, int(round(duration / world.Ts)))


def _init_acc(z: Array) -> Accumulators:
    return Accumulators(*([z] * (len(Accumulators._fields) - 1)), watch=status_mod.init(z.dtype))


# Accumulator fields that add over steps / take the running max (initial value 0 for both); the others
# (n, the previous-step memories u_prev, cond_prev, V_prev, and the status detectors) are carried state.
SUM_FIELDS = ("sum_e2", "sum_abs_e", "n_effort", "effort_nn", "effort_s", "tv_u", "thm_cond", "thm_pairs",
              "thm_decr", "sum_t", "sum_t2", "sum_en", "sum_ten")
MAX_FIELDS = ("max_abs_e", "max_F")
ARGMAX_FIELDS = {"t_max_e": "max_abs_e"}  # field: the maximum whose step it records (reset with it)


def restart_sums(state: LoopState) -> LoopState:
    """``state`` with the accumulators' sums and maxima reset to 0 (a segment then sums its own steps only).

    The count ``n``, the previous-step memories (``u_prev``, ``cond_prev``, ``V_prev``: the first step
    of the segment still pairs with the step before it, as in the whole run) and the status detectors
    are kept. :func:`merge_segments` recombines the segments' accumulators.
    """
    acc = state.acc
    zero = {f: jnp.zeros_like(getattr(acc, f)) for f in SUM_FIELDS + MAX_FIELDS + tuple(ARGMAX_FIELDS)}
    return state._replace(acc=acc._replace(**zero))


def merge_segments(starts: LoopState, ends: Accumulators) -> Accumulators:
    """The accumulators of a whole run from its consecutive segments (leading axis: segment, in time order).

    Args:
      starts: each segment's initial state, as given to ``simulate(init=...)`` (after :func:`restart_sums`).
      ends: each segment's final accumulators (``SimResult.acc``), leaves ``(n_segments,)``.

    Returns:
      Sums added over segments, maxima the max of the segments' maxima (the time of the maximum error
      that of the first segment reaching it), ``n`` the sum of each segment's steps counted; the carried
      memories and the status detectors those of the last segment. Equals the accumulators of one run
      over the same steps to rounding (the sums' order differs).
    """
    out = {f: jnp.sum(getattr(ends, f), axis=0) for f in SUM_FIELDS}
    out.update({f: jnp.max(getattr(ends, f), axis=0) for f in MAX_FIELDS})
    for f, of in ARGMAX_FIELDS.items():
        first = jnp.argmax(getattr(ends, of), axis=0)  # the first segment holding the maximum
        out[f] = jnp.take_along_axis(getattr(ends, f), first[None], axis=0)[0]
    out["n"] = jnp.sum(ends.n - starts.acc.n, axis=0)
    last = jax.tree_util.tree_map(lambda a: a[-1], ends)
    return last._replace(**out)


def _update_acc(acc: Accumulators, live: Array, k, t, e, F, F_d, u, u_app, aux, u_n_star, window,
                lim: status_mod.Limits) -> Accumulators:
    f = live.astype(e.dtype)
    in_win = f * (t < window).astype(e.dtype)
    cond = (aux.rho_hat >= jnp.abs(u_n_star - aux.u_NN)).astype(e.dtype)
    pair = f * (acc.n > 0).astype(e.dtype)
    en = aux.e_norm
    return Accumulators(
        n=acc.n + f,
        sum_e2=acc.sum_e2 + f * e * e,
        sum_abs_e=acc.sum_abs_e + f * jnp.abs(e),
        max_abs_e=jnp.where(live, jnp.maximum(acc.max_abs_e, jnp.abs(e)), acc.max_abs_e),
        t_max_e=jnp.where(live & (jnp.abs(e) > acc.max_abs_e), t, acc.t_max_e),
        max_F=jnp.where(live, jnp.maximum(acc.max_F, F), acc.max_F),
        n_effort=acc.n_effort + in_win,
        effort_nn=acc.effort_nn + in_win * jnp.abs(aux.u_NN),
        effort_s=acc.effort_s + in_win * jnp.abs(aux.u_s),
        tv_u=acc.tv_u + pair * jnp.abs(u - acc.u_prev),
        u_prev=jnp.where(live, u, acc.u_prev),
        thm_cond=acc.thm_cond + f * cond,
        thm_pairs=acc.thm_pairs + pair * acc.cond_prev,
        thm_decr=acc.thm_decr + pair * acc.cond_prev * (aux.V < acc.V_prev).astype(e.dtype),
        cond_prev=jnp.where(live, cond, acc.cond_prev),
        V_prev=jnp.where(live, aux.V, acc.V_prev),
        sum_t=acc.sum_t + f * t,
        sum_t2=acc.sum_t2 + f * t * t,
        sum_en=acc.sum_en + f * en,
        sum_ten=acc.sum_ten + f * t * en,
        watch=status_mod.update(acc.watch, lim, live, k, e, F, F_d, u_app),
    )


def _finite(tree, leaf=lambda x: x) -> Array:
    """Whether every leaf of ``tree`` is finite (``leaf``: the batch runner's layout hint, else identity)."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf(l))) for l in jax.tree_util.tree_leaves(tree)]))


class Period(NamedTuple):
    """What happens in one control period (see :func:`control_period`)."""

    meas: Measurement
    u: Array  # commanded u_k, V
    u_applied: Array  # applied over the period (after the delay), V
    u_drive: Array  # after q(u), V
    aux: Any  # ControlAux
    plant_state: plant_mod.PlantState  # at the end of the period
    amp: Array  # amplifier output at the end of the period, N
    ctrl_state: Any
    queue: Array  # delay line
    F: Array  # contact force at the end of the period, N


def control_period(controller, params, world: World, mem, ps, amp, cs, queue, ref: RefSample, noise_k,
                   unroll_substeps: int = 1, F0: Array | None = None) -> Period:
    """One control period ``[t_k, t_k + Ts)``: sample, control, delay, drive, RK4 substeps.

    The single definition of the sampled loop, used by :func:`simulate` and by
    the linearisation in :mod:`jaxforce.analysis.certificate`. ``mem`` is passed
    separately so the caller may give the exponent as structure. ``F0``: the
    contact force at ``ps`` if the caller has it (N). The force at the end of
    each substep (which the amplifier needs) is handed to the next substep's
    first RK4 stage, so eq. 2 is evaluated four times per substep, not five.
    """
    p, sens = world.plant, world.sensors
    h = world.Ts / world.substeps
    meas = Measurement(measure_force(amp, noise_k, sens), measure_position(ps.x, sens))
    u, cs_new, aux = controller.step(params, cs, meas, ref, world.Ts)
    if world.delay == 0:
        u_app, queue_new = u, queue
    else:
        u_app, queue_new = queue[0], jnp.concatenate([queue[1:], u[None]])
    u_drv = drive_output(u_app, p.drive)

    def substep(_, y):
        ps_i, amp_i, F_i = y
        ps_i = plant_mod.step(ps_i, u_drv, h, p, mem, F_i)
        F_i = contact_force(ps_i.x, ps_i.v, mem)
        if sens.amp_filter:
            amp_i = amplifier_update(amp_i, F_i, h, sens)
        return ps_i, amp_i, F_i

    F0 = contact_force(ps.x, ps.v, mem) if F0 is None else F0
    ps_new, amp_new, F_new = jax.lax.fori_loop(0, world.substeps, substep, (ps, amp, F0), unroll=unroll_substeps)
    if not sens.amp_filter:
        amp_new = F_new
    return Period(meas, u, u_app, u_drv, aux, ps_new, amp_new, cs_new, queue_new, F_new)


def _rest(controller, params, world: World, mem, x0, dtype) -> tuple:
    """The carry a run starts from: the plant at rest at ``x0``, the controller's initial state, empty sums."""
    ps0 = plant_mod.initial_state(jnp.asarray(x0, dtype))
    amp0 = contact_force(ps0.x, ps0.v, mem)
    cs0 = controller.init(params)
    queue0 = jnp.zeros((world.delay,), dtype)
    status0 = Status(jnp.int32(OK), jnp.int32(-1))
    return ps0, amp0, cs0, queue0, _init_acc(jnp.zeros((), dtype)), status0


def initial_state(controller: Controller, params: Any, world: World, x0: float | Array = 0.0,
                  dtype: Any = None) -> LoopState:
    """The :class:`LoopState` a run without ``init`` starts from (step 0; ``dtype``: default float).

    ``simulate(..., init=initial_state(...), horizon=T)`` equals ``simulate(..., horizon=T)``, so
    segments of a run (the first one included) can be batched alike (``vmap`` over states).
    """
    mem = world.membrane
    nu = static_exponent(mem.nu)
    if nu is not None:
        mem = mem.replace(nu=nu)
    dtype = jnp.result_type(float) if dtype is None else dtype
    return LoopState(*_rest(controller, params, world, mem, x0, dtype), k=jnp.int32(0))


@jax.jit(static_argnames=("controller", "n_steps", "options", "nu_static", "hints", "horizon"))
def _simulate(
    controller, params, world: World, reference: Reference, noise, x0, init=None, *, n_steps: int,
    options: SimOptions, nu_static: float | None = None, hints: bool = False, horizon: int | None = None,
):
    p, mem, sens = world.plant, world.membrane, world.sensors
    if nu_static is not None:
        # The Hunt-Crossley exponent is a known constant (1.5 by default): as a
        # Python float it selects the cheap exact power in contact.safe_pow.
        mem = mem.replace(nu=nu_static)
    Ts = world.Ts
    dtype = noise.dtype
    carry0 = _rest(controller, params, world, mem, x0, dtype)
    horizon = n_steps if horizon is None else horizon
    # The reference depends on time only: evaluated for all steps before the loop (vectorised),
    # not inside it, where XLA:CPU recomputed its sin/cos in every kernel that needs F_d.
    if init is None and horizon == n_steps:  # a whole run from rest
        ks = jnp.arange(n_steps, dtype=jnp.int32)
        F_ds, dF_ds = evaluate(reference, ks.astype(dtype) * Ts)
        lim = status_mod.limits(options.status, F_ds, p.drive.u_max, Ts, n_steps)
    else:  # steps k0 .. k0 + n_steps - 1 of a run of `horizon` steps: its reference, noise and limits
        if init is not None:  # the given state, in the carry's types (so the scan's carry is consistent)
            carry0 = jax.tree_util.tree_map(lambda d, v: jnp.asarray(v, d.dtype),
                                            carry0, (init.plant, init.amp, init.ctrl, init.queue, init.acc,
                                                     init.status))
        k0 = jnp.int32(0) if init is None else jnp.asarray(init.k, jnp.int32)
        F_all, dF_all = evaluate(reference, jnp.arange(horizon, dtype=jnp.int32).astype(dtype) * Ts)
        lim = status_mod.limits(options.status, F_all, p.drive.u_max, Ts, horizon)
        ks = k0 + jnp.arange(n_steps, dtype=jnp.int32)
        cut = lambda a: jax.lax.dynamic_slice_in_dim(a, k0, n_steps)
        F_ds, dF_ds, noise = cut(F_all), cut(dF_all), cut(noise)
    H = loop_hints(hints)  # identities unless the batch runner switched them on (jaxforce._xla.hints)

    def body(carry, inp):
        ps, amp, cs, queue, acc, status = carry
        k, noise_k, F_d, dF_d = inp
        t = k.astype(dtype) * Ts
        # Without the amplifier the carried amplifier output is the contact force of ps itself.
        F_true = contact_force(ps.x, ps.v, mem) if sens.amp_filter else amp
        per = control_period(controller, params, world, mem, ps, amp, cs, queue, RefSample(F_d, dF_d), noise_k,
                             options.unroll_substeps, F_true)
        meas, u, u_app, aux = per.meas, per.u, per.u_applied, per.aux
        ps_new, amp_new, cs_new, queue_new = per.plant_state, per.amp, per.ctrl_state, per.queue
        # Ideal nonlinear input of eq. 12 from the true state: b u_n* = m x'' + c x' + k x + f_n, which
        # by eq. 1 (with the drive output held over the period) is b q(u) - F: no second evaluation
        # of the friction law is needed.
        u_n_star = per.u_drive - F_true / p.b
        F_new = per.F

        live = status.code == OK
        finite = _finite((ps_new, u, cs_new), H.leaf)
        code = jnp.where(~finite, NONFINITE, jnp.where(jnp.abs(F_new) > options.force_limit, BOUND, OK))
        newly_bad = live & (code != OK)
        status_new = Status(
            jnp.where(newly_bad, code, status.code).astype(jnp.int32),
            jnp.where(newly_bad, k, status.step).astype(jnp.int32),
        )
        keep = H.stored(live & ~newly_bad)
        sel = lambda new, old: jax.tree_util.tree_map(lambda a_, b_: jnp.where(keep, a_, b_), new, old)
        acc_new = _update_acc(acc, live, k, t, F_d - F_true, F_true, F_d, u, u_app, aux, u_n_star,
                              options.effort_window, lim)
        carry_new = H.carry((sel(ps_new, ps), sel(amp_new, amp), sel(cs_new, cs), sel(queue_new, queue), acc_new,
                             status_new))
        out = None
        if options.record:
            out = Trajectory(
                t=t, F_d=F_d, F=F_true, F_meas=meas.F, x=ps.x, v=ps.v, u=u, u_applied=u_app,
                u_F=aux.u_F, u_NN=aux.u_NN, u_s=aux.u_s, s=aux.s, rho_hat=aux.rho_hat,
                w_norm=aux.w_norm, V=aux.V, e_norm=aux.e_norm, u_n_star=u_n_star,
            )
        return carry_new, out

    step_fn = jax.checkpoint(body) if options.checkpoint else body
    (ps, amp, cs, queue, acc, status), traj = jax.lax.scan(step_fn, carry0, (ks, noise, F_ds, dF_ds),
                                                           unroll=options.unroll)
    final = LoopState(ps, amp, cs, queue, acc, status, ks[-1] + 1)
    diagnosis = status_mod.diagnose(acc.watch, lim, acc.n)
    code, step = status_mod.classify(diagnosis)
    finished = status.code == OK  # a diagnosis never overrides a divergence
    status = Status(jnp.where(finished, code, status.code), jnp.where(finished, step, status.step))
    return SimResult(traj, acc, status, ps, cs, diagnosis, final)


def _check_simulate(controller, params, world, reference, duration, n_steps, x0, options, horizon) -> int:
    """The argument checks of :func:`simulate`, in argument order; returns the number of steps."""
    check_controller(controller, "simulate")
    check_params(controller, params, "simulate")
    check_world(world, "simulate")
    if not isinstance(reference, Reference):
        raise refuse("simulate", "reference", reference, "a jaxforce.Reference, e.g. jaxforce.sinusoid(0.5)")
    if n_steps is None:
        d = 5.0 if duration is None else duration
        if isinstance(d, jax.core.Tracer) or not isinstance(d, NUMERIC) or isinstance(d, bool) or np.ndim(d):
            raise refuse("simulate", "duration", d, "a static Python number of seconds (it fixes the scan length: "
                          "pass it outside jit, or mark it static with jax.jit(..., static_argnames=...)), "
                          f"in [Ts = {world.Ts:g}, 1e5] s")
        n_steps = n_steps_for(float(d), world)
    static_count("simulate", "n_steps", n_steps)
    check_int("simulate", "n_steps", n_steps, 1, 10**8)
    static_count("simulate", "horizon", horizon)
    if not isinstance(x0, NUMERIC) or np.shape(x0) != ():
        raise refuse("simulate", "x0", x0, "a number (the initial position, m), or a 0-d array (vmap over starts "
                      "for a batch)")
    if not isinstance(options, SimOptions):
        raise refuse("simulate", "options", options, "a jaxforce.SimOptions, e.g. SimOptions(record=False)")
    return n_steps


def simulate(
    controller: Controller,
    params: Any,
    world: World,
    reference: Reference,
    key: Array | None = None,
    *,
    duration: float | None = None,
    n_steps: int | None = None,
    x0: float | Array = 0.0,
    options: SimOptions = SimOptions(),
    allow_unstable: bool = False,
    noise: Array | None = None,
    hints: bool | None = None,
    init: LoopState | None = None,
    horizon: int | None = None,
) -> SimResult:
    """Simulate the closed loop.

    Composes with ``jax.vmap`` (over ``params``, ``world``, ``reference``,
    ``key``, ``x0``) and ``jax.grad`` (through ``params`` and the data fields
    of ``world``).

    Speed: a concrete membrane exponent in ``contact.FAST_EXPONENTS`` (the
    default 1.5) compiles a loop with ``x**1.5`` as ``x * sqrt(x)``; a traced
    ``nu`` (under ``jit``/``vmap``/``grad``) or any other value uses the
    general power (so switching ``nu`` between the two kinds compiles once
    more). On CPU, set the XLA flag described in ``docs/performance.md``
    before JAX starts: it makes the whole loop one kernel (~6x faster).

    Args:
      controller: a controller object (``jaxforce.controller("proposed")``, ...).
      params: its parameter pytree.
      world: plant, membrane, sensors and timing.
      reference: force reference.
      key: PRNG key for the force-sensor noise (``jax.random.PRNGKey(seed)`` or ``jax.random.key(seed)``),
        or an integer seed (a Python int or a 0-d integer array, which may be traced), used as
        ``jax.random.PRNGKey(seed)``: ``key=3`` is ``key=jax.random.PRNGKey(3)``. Default ``PRNGKey(0)``.
      duration: simulated time, s (default 5 s); or give ``n_steps``. Static: a Python number, not a
        traced value (the number of steps fixes the length of the scan, so it cannot depend on a value
        under ``jit``; pass it through ``static_argnames`` or a closure).
      n_steps: number of control steps (overrides ``duration``); static, a Python int, as ``duration``
        (and ``horizon``).
      x0: initial position, m (0: touching the membrane; < 0: out of contact), a number or 0-d array
        (``vmap`` over starts for a batch), inside the stage travel ``world.plant.travel`` (checked when
        concrete).
      options: :class:`SimOptions`.
      allow_unstable: simulate gains that fail the controller's static
        stability test (Hurwitz) instead of refusing them.
      noise: ``(n_steps,)`` standard-normal noise samples to use instead of
        drawing them from ``key`` (for replay and reference comparisons).
      hints: XLA:CPU layout hints for batched loops (same values; see
        :mod:`jaxforce._xla.hints`); default: as the batch runner set them.
      init: continue a run from this :class:`LoopState` (e.g. a previous
        call's ``SimResult.final``; ``x0`` is then unused): steps
        ``init.k .. init.k + n_steps - 1`` of it are simulated. Default: a
        run from rest at step 0. It may be traced (``vmap`` over states,
        ``jax.lax.stop_gradient`` of a saved state for truncated gradients).
      horizon: number of steps of the whole run this call is a segment of
        (default ``init.k + n_steps``, or ``n_steps`` without ``init``): the
        noise drawn from ``key`` (or given, then of shape ``(horizon,)``), the
        reference samples and the status detectors' limits are those of the
        whole run, so that consecutive segments reproduce it. Required when
        ``init.k`` is traced; ``init.k + n_steps <= horizon`` is checked when
        it is concrete (a traced ``init.k`` past the end is clamped by
        ``dynamic_slice``).

    Returns:
      :class:`SimResult` (its ``status`` and ``diagnosis`` judge steps ``0 ..
      init.k + n_steps - 1`` of the run: the carried detectors see them all).

    Raises:
      ParameterError: before anything compiles, one line naming the argument, what it got and what is
        allowed: an argument of the wrong kind (a controller name instead of a controller, a world or
        reference that is not one, a key that is neither a key nor a seed), a traced ``duration``,
        ``n_steps`` or ``horizon``, an ``x0`` or params leaf of the wrong shape (params: the shapes of the
        controller's ``default_params()``, sizes such as the number of RBF centres free), a bad step
        count, horizon or noise shape, a start off the stage, or gains that fail the stability test.
        Only Python types and static shapes are checked, never traced values.
    """
    warn_if_slow_cpu_loops()
    n_steps = _check_simulate(controller, params, world, reference, duration, n_steps, x0, options, horizon)
    if init is None and _concrete(x0) is not None and np.ndim(x0) == 0:
        check_start(world, x0)  # a start off the stage would run, and diverge (traced x0: checked by the caller)
    if init is not None and not isinstance(init, LoopState):
        raise ParameterError(f"simulate: init must be a LoopState (a SimResult.final); got {type(init).__name__}")
    k0 = None
    if init is not None and not isinstance(init.k, jax.core.Tracer):
        k0 = int(np.asarray(init.k))
    if horizon is None:
        if init is not None and k0 is None:
            raise ParameterError("simulate: horizon (the whole run's number of steps) is required when init.k is traced")
        horizon = n_steps + (k0 or 0)
    check_int("simulate", "horizon", horizon, n_steps, 10**8)
    if k0 is not None and not 0 <= k0 <= horizon - n_steps:
        raise ParameterError(f"simulate: init.k = {k0} with n_steps = {n_steps} runs past horizon = {horizon}; "
                             f"allowed: 0 <= init.k <= {horizon - n_steps}")
    check = getattr(controller, "check", None)
    if check is not None and not allow_unstable:
        check(params)
    if noise is None:
        noise = jax.random.normal(key_of(key), (horizon,), dtype=jnp.result_type(float))
    elif np.shape(noise)[-1:] != (horizon,):
        raise ParameterError(f"simulate: noise must have shape ({horizon},); got {np.shape(noise)}")
    return _simulate(
        controller, params, world, reference, noise, x0, init, n_steps=n_steps, options=options,
        nu_static=static_exponent(world.membrane.nu), hints=hints_active() if hints is None else hints,
        horizon=None if horizon == n_steps and init is None else horizon,
    )


def diverged(status: Status) -> list[tuple[tuple[int, ...], int, str]]:
    """List ``(batch index, step, reason)`` for every diverged run in a (batched) status.

    Divergence only (codes 1-2): runs with a diagnosis (limit cycle, contact
    lost, saturated, large error) finished and are not listed; see
    :func:`diagnosed`.
    """
    return _listed(status, is_diverged)


def diagnosed(status: Status) -> list[tuple[tuple[int, ...], int, str]]:
    """List ``(batch index, onset step, name)`` for every run with a diagnosis (codes 3-6)."""
    return _listed(status, is_diagnosed)


def _listed(status: Status, which) -> list[tuple[tuple[int, ...], int, str]]:
    code = np.asarray(status.code)
    step = np.asarray(status.step)
    hit = np.asarray(which(code))
    out = []
    for idx in zip(*np.nonzero(hit)) if code.ndim else ([()] if hit else []):
        idx = tuple(int(i) for i in idx)
        out.append((idx, int(step[idx]), STATUS_NAMES[int(code[idx])]))
    return out


class SimulationDiverged(RuntimeError):
    """Raised by :func:`raise_if_diverged`."""


def raise_if_diverged(status: Status, Ts: float | None = None) -> None:
    """Raise :class:`SimulationDiverged` naming each diverged element and step."""
    bad = diverged(status)
    if bad:
        parts = []
        for idx, step, why in bad[:10]:
            when = f" (t = {step * Ts:.4f} s)" if Ts else ""
            parts.append(f"element {idx if idx else '(single run)'}: {why} at step {step}{when}")
        more = f" and {len(bad) - 10} more" if len(bad) > 10 else ""
        raise SimulationDiverged("simulation diverged: " + "; ".join(parts) + more)
