"""Tuning configuration: TOML (``tomllib``) into small frozen dataclasses, checked before any compile.

Layout of a config file (every table optional except ``[tune]``)::

    name = "paper references, single layer"
    seed = 0
    dtype = "float64"            # or "float32"
    controller = "proposed"      # any registered controller
    start_params = ""            # optional parameter file to start from

    [tune]                       # which leaves, by dotted path (see tuning.reparam)
    params = ["gains.mu", "gains.alpha", "rbf.kappa"]
    [tune.bounds]                # optional [lo, hi] per parameter, each a number or an array
    "gains.alpha" = [1e-3, 0.1]  # broadcastable to the parameter (rbf.centres: inside rbf_box)
    [tune.transforms]            # optional: auto | log | shifted_log | identity
    "rbf.centres" = "identity"

    [train] / [heldout]          # scenario sets (see ScenarioConfig)
    [objective]                  # see ObjectiveConfig
    [optimizer]                  # see OptimizerConfig
    [baseline]                   # see BaselineConfig
    [output]                     # dir, checkpoint_every

A field whose default is a list must be a TOML array: a string (``params = "gains.mu"``) or a number
is refused, never split into characters.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

import jaxforce
from jaxforce import ParameterError
from jaxforce.analysis.certificate import FORCES
from jaxforce.io import read_mapping
from jaxforce.validation import check_list, scalar_annotation

from .reparam import Reparam
from .shipped import locate


def _check_pos(where: str, name: str, v: Any, *, integer: bool = False, allow_zero: bool = False) -> None:
    ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok_type or not math.isfinite(v) or (v < 0 if allow_zero else v <= 0):
        kind = "an integer" if integer else "a number"
        rel = ">= 0" if allow_zero else "> 0"
        raise ParameterError(f"{where}.{name} = {v!r} must be {kind} {rel}")


def _choice(where: str, name: str, v: Any, choices: tuple[str, ...]) -> None:
    if v not in choices:
        raise ParameterError(f"{where}.{name} = {v!r} is not one of {list(choices)}")


def _check_fields(obj: Any, where: str, names: dict | None = None) -> None:
    """Every field of dataclass ``obj`` holds a value of its annotated type, before any range check
    compares it: a list or tuple where the default is one (:func:`jaxforce.validation.check_list`), and
    for the scalar annotations ``bool``, ``int``, ``float`` (finite) and ``str`` (each optionally
    ``| None``) a value of that type, as do the elements of ``tuple[float, ...]`` / ``tuple[int, ...]`` /
    ``tuple[str, ...]``. ``names`` maps a field to its name in the TOML file (``out_dir`` -> ``output.dir``)."""
    names = names or {}
    for f in dataclasses.fields(obj):
        v, label = getattr(obj, f.name), names.get(f.name, f"{where}.{f.name}")
        if isinstance(f.default, tuple):
            check_list(*label.rsplit(".", 1), v)
        ann = str(f.type).replace(" ", "")
        if ann.startswith("tuple[") and ann.endswith(",...]"):
            for x in v:
                _check_type(label, x, *scalar_annotation(ann[len("tuple["):-len(",...]")]), element=True)
        else:
            _check_type(label, v, *scalar_annotation(ann))


# Ranges beyond the type: what the simulator runs (jaxforce.reference: freq <= 1000 Hz; jaxforce.simulate:
# at most 1e8 control steps of 1 ms), plant factors b_scale / m_scale, and the learning rate in z.
MAX_FREQ = 1000.0  # Hz
MAX_DURATION = 1e5  # s
MAX_PLANT_SCALE = 100.0
MAX_LR = 10.0  # log-gain units per step

_KINDS = {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}


def _check_type(label: str, v: Any, kind: type | None, optional: bool, element: bool = False) -> None:
    """``v`` is of scalar type ``kind`` (:func:`jaxforce.validation.scalar_annotation`; ``None``: not
    checked here), or ``None`` where ``optional``."""
    if kind is None or (optional and v is None):
        return
    ok = {bool: isinstance(v, bool),
          int: isinstance(v, int) and not isinstance(v, bool),
          float: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v),
          str: isinstance(v, str)}[kind]
    if not ok:
        what = f"{label}: {v!r}" if element else f"{label} = {v!r}"
        each = "each element " if element else ""
        raise ParameterError(f"{what}; allowed: {each}{_KINDS[kind]}" + (" or unset" if optional else ""))


def _is_number_tree(v: Any) -> bool:
    """A number (not a bool) or a (nested) list of numbers."""
    if isinstance(v, (list, tuple)):
        return all(_is_number_tree(x) for x in v)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def bound_value(name: str, side: str, v: Any) -> float | list:
    """One side (``lo`` or ``hi``) of ``tune.bounds.<name>``: a finite number, or a (nested) list of finite
    numbers (an array bound, broadcast against the parameter; checked in :func:`build_reparam`). Units:
    those of the parameter."""
    a = None
    if _is_number_tree(v):
        try:
            a = np.asarray(v, dtype=float)
        except ValueError:  # ragged nested lists
            a = None
    if a is None or not a.size or not np.all(np.isfinite(a)):
        raise ParameterError(f"tune.bounds.{name}: {side} = {v!r}; allowed: a finite number or a rectangular "
                             "(nested) list of finite numbers broadcastable to the parameter")
    return float(a) if a.ndim == 0 else a.tolist()


def check_bound_shape(name: str, side: str, bound: Any, shape: tuple) -> None:
    """An array bound broadcasts to the parameter's ``shape`` (without growing it)."""
    bs = np.shape(bound)
    try:
        ok = np.broadcast_shapes(bs, shape) == tuple(shape)
    except ValueError:
        ok = False
    if not ok:
        raise ParameterError(f"tune.bounds.{name}: {side} has shape {bs}; allowed: a number or an array "
                             f"broadcastable to the parameter's shape {tuple(shape)}")


@dataclasses.dataclass(frozen=True)
class ScenarioConfig:
    """A set of scenarios: the product freqs x membranes x plant variations x seeds.

    Attributes:
      world: world preset (``default``, ``ideal``, ``harsh``).
      freqs: reference frequencies, Hz (the paper's sinusoid, 0 to 0.2 N).
      duration: simulated time per scenario, s.
      membranes: membrane presets (``single_layer``, ``two_layer``).
      n_sampled: extra membranes drawn from the spec's ranges (nu in [1.2, 1.9],
        lambda log-uniform in [5e3, 1e5], gamma = 1.5 a_hc lambda with a_hc
        uniform in [5, 100] s/m: ``jaxforce.world.TISSUE_BOX``), from ``membrane_seed``.
      membrane_seed: seed of those draws (held-out sets use another one).
      b_scale: plant variations, factors on the plant's ``b`` (controller keeps ``b_hat``).
      m_scale: factors on the plant mass ``m`` (paired with ``b_scale`` element-wise
        when both have the same length > 1, else a product).
      seeds: noise seeds (integers) of the force sensor.
    """

    world: str = "default"
    freqs: tuple[float, ...] = (0.2, 0.5, 1.0)
    duration: float = 2.0
    membranes: tuple[str, ...] = ("single_layer",)
    n_sampled: int = 0
    membrane_seed: int = 0
    b_scale: tuple[float, ...] = (1.0,)
    m_scale: tuple[float, ...] = (1.0,)
    seeds: tuple[int, ...] = (0,)

    def check(self, where: str) -> None:
        _check_fields(self, where)
        _choice(where, "world", self.world, tuple(jaxforce.WORLD_PRESETS))
        for m in self.membranes:
            _choice(where, "membranes", m, tuple(jaxforce.MEMBRANES))
        for f in self.freqs:
            if not 0 < f <= MAX_FREQ:
                raise ParameterError(f"{where}.freqs: {f!r} Hz; allowed: a frequency in (0, {MAX_FREQ:g}] Hz")
        if not 0 < self.duration <= MAX_DURATION:
            raise ParameterError(f"{where}.duration = {self.duration!r} s; allowed: (0, {MAX_DURATION:g}] s")
        _check_pos(where, "n_sampled", self.n_sampled, integer=True, allow_zero=True)
        for b in self.b_scale + self.m_scale:
            if not 0 < b <= MAX_PLANT_SCALE:
                raise ParameterError(f"{where}.b_scale/m_scale: {b!r}; allowed: a factor in (0, {MAX_PLANT_SCALE:g}]")
        if self.membrane_seed < 0:
            raise ParameterError(f"{where}.membrane_seed = {self.membrane_seed!r}; allowed: an integer >= 0")
        if not self.freqs:
            raise ParameterError(f"{where}.freqs is empty; allowed: a list of at least one frequency > 0 (Hz)")
        if not self.seeds:
            raise ParameterError(f"{where}.seeds is empty; allowed: a list of at least one integer >= 0")
        if not (self.membranes or self.n_sampled):
            raise ParameterError(f"{where}.membranes is empty and {where}.n_sampled = 0; allowed: at least one "
                                 f"membrane preset {sorted(jaxforce.MEMBRANES)} or n_sampled >= 1")
        if not self.b_scale or not self.m_scale:
            raise ParameterError(f"{where}.b_scale/m_scale is empty; allowed: a list of at least one factor > 0")
        for s in self.seeds:  # each an integer: _check_fields
            if s < 0:
                raise ParameterError(f"{where}.seeds: {s!r} must be an integer >= 0")

    def n_membranes(self) -> int:
        return len(self.membranes) + int(self.n_sampled)

    def n_variations(self) -> int:
        if len(self.b_scale) == len(self.m_scale) and len(self.b_scale) > 1:
            return len(self.b_scale)
        return len(self.b_scale) * len(self.m_scale)

    def size(self) -> int:
        """Number of scenarios of the set (known before anything is built)."""
        return len(self.freqs) * self.n_membranes() * self.n_variations() * len(self.seeds)


@dataclasses.dataclass(frozen=True)
class ObjectiveConfig:
    """Per-scenario loss ``J_i`` (in mN for the force terms) and its aggregation over scenarios.

    ``J_i = 1e3 (w_rmse RMSE + w_maxae MaxAE~ + w_overshoot relu(max_F - F_limit))
    + w_effort mean|u_n| + w_tv tv_u / duration``; a diverged scenario gets
    ``diverged_penalty`` instead (finite, no gradient).

    Attributes:
      maxae: ``hard`` (the true running max, its subgradient) or ``pnorm``
        (``(mean |e|^p)^(1/p)`` from the recorded trajectory, smooth); the
        report always shows the true MaxAE.
      p: exponent of the p-norm.
      aggregate: ``mean``, ``worst`` (max over scenarios) or ``cvar``
        (mean of the worst ``ceil(cvar_alpha N)`` scenarios).
      transform: ``none``, ``log`` (aggregate ``log J_i``: a geometric mean,
        so that a few oscillating scenarios with J ~ 100x the others do not
        dominate the gradient) or ``hinge`` (aggregate ``log(1 + max(J_i -
        hinge_mN, 0))``: a pass-count surrogate for a MaxAE criterion; every
        scenario at or under ``hinge_mN`` costs nothing, one above it costs
        more the further it is, and a hopeless one only logarithmically).
      hinge_mN: the ``hinge`` transform's threshold, in the units of J (mN for
        the MaxAE term), > 0; e.g. a margin under the box's 20 mN pass line.
      w_radius: weight of the certificate's barrier (0: off). Added to the
        aggregated loss: ``w_radius`` times ``jaxforce.radius_barrier(r,
        radius_max, radius_width)`` of the worst ``r`` over the batch's
        scenarios and ``radius_forces``, where ``r`` is a scenario's
        sampled-loop radius (``jaxforce.loop_radius`` in its world) and
        ``radius_max`` is ``optimizer.radius_max``. Costs one linearisation per distinct world
        and force (3 s of simulated time each).
      radius_forces: operating forces of the certificate, N, each in (0, 10].
      radius_width: softness of the barrier, dimensionless (> 0).
    """

    w_rmse: float = 1.0
    w_maxae: float = 1.0
    maxae: str = "hard"
    p: float = 8.0
    w_effort: float = 0.0
    w_tv: float = 0.0
    w_overshoot: float = 0.0
    F_limit: float = 0.21
    aggregate: str = "mean"
    cvar_alpha: float = 0.25
    transform: str = "none"
    hinge_mN: float = 18.0
    diverged_penalty: float = 1000.0
    w_radius: float = 0.0
    radius_forces: tuple = FORCES
    radius_width: float = 0.02

    def check(self) -> None:
        w = "objective"
        _check_fields(self, w)
        for n in ("w_rmse", "w_maxae", "w_effort", "w_tv", "w_overshoot"):
            _check_pos(w, n, getattr(self, n), allow_zero=True)
        _choice(w, "maxae", self.maxae, ("hard", "pnorm"))
        _choice(w, "aggregate", self.aggregate, ("mean", "worst", "cvar"))
        _choice(w, "transform", self.transform, ("none", "log", "hinge"))
        _check_pos(w, "hinge_mN", self.hinge_mN)
        _check_pos(w, "p", self.p)
        _check_pos(w, "F_limit", self.F_limit)
        _check_pos(w, "diverged_penalty", self.diverged_penalty)
        if not 0 < self.cvar_alpha <= 1:
            raise ParameterError(f"objective.cvar_alpha = {self.cvar_alpha!r} must be in (0, 1]")
        _check_pos(w, "w_radius", self.w_radius, allow_zero=True)
        _check_pos(w, "radius_width", self.radius_width)
        forces = self.radius_forces
        if not isinstance(forces, (list, tuple)) or not forces:
            raise ParameterError(f"objective.radius_forces = {forces!r} must be a non-empty list of forces in (0, 10] N")
        for F0 in forces:
            if isinstance(F0, bool) or not isinstance(F0, (int, float)) or not 0 < F0 <= 10:
                raise ParameterError(f"objective.radius_forces: {F0!r} must be a force in (0, 10] N")


@dataclasses.dataclass(frozen=True)
class OptimizerConfig:
    """Adam with global-norm clipping and ``apply_if_finite``, LR schedule, annealed SMC boundary layer.

    Attributes:
      iterations: gradient steps.
      lr: peak learning rate (in ``z``: 0.05 is a 5 % relative change of a log-space gain).
      schedule: ``constant``, ``cosine`` (to ``lr_final_frac * lr``) or ``exponential``.
      warmup: linear warm-up steps.
      clip_norm: global-norm clip of the ``z``-gradient.
      scenario_clip: clip each scenario's gradient to this norm before
        aggregating (0: off; see :meth:`tuning.objective.Objective.loss_and_grad`).
      guard: trust-region guard: simulate the batch again at the proposed point
        (same scenarios and noise) and accept the step only if the loss does
        not rise by more than ``guard_tol`` (relative); a rejected step keeps
        ``z`` and multiplies the step scale by ``guard_shrink``, an accepted one
        by ``guard_grow`` (capped at ``guard_scale``). Costs one forward batch per step
        (counted in the simulation budget). Needed where a stability cliff is
        invisible to the local gradient (robust config).
      guard_scale: the trust region's largest step scale, and its start: the
        step is ``guard_scale`` x Adam's update until the guard rejects one
        (1: Adam's own step). A few-step run of a sampling estimator on a rough
        objective needs it (docs/tuning.md, "Trust region"). Needs ``guard``.
      radius_max: stability margin of the certificate: a point is certified when
        ``jaxforce.stability_report(...).ok`` and every sampled-loop spectral
        radius is <= ``radius_max`` (1: no margin). Used by the guard and to
        choose the recommended point.
      batch_size: scenarios per step (0: all of the training set; else a random subset).
      resample_noise: draw fresh sensor noise each step (else the fixed seeds).
      boundary_start, boundary_end: SMC boundary layer (units of ``s ~ 1e-5``)
        annealed geometrically over the run; the result is evaluated with the exact sign.
      smoothing_start, smoothing_end: randomised smoothing (std of a Gaussian
        offset of ``z`` drawn per scenario and step; 0: off), annealed linearly
        over the run. The step then descends the Gaussian-smoothed objective
        ``E[L(z + sigma eps)]``, whose gradient stays informative where the exact
        objective is rough on scales below ``sigma`` (see docs/tuning.md); the
        guard compares both points with the same offsets.
      estimator: the gradient estimator (:mod:`tuning.estimators`), one of :data:`ESTIMATORS`:
        ``auto`` (the default: ``pathwise``, or ``zero_order`` with a trust region where a training
        scenario's pathwise derivative at the start is over 100x its objective, :mod:`tuning.auto`),
        ``pathwise`` (the exact autodiff gradient of the batch loss), ``smoothing`` (randomised
        smoothing: the pathwise gradient at ``samples`` Gaussian offsets per scenario),
        ``alpha_order`` (Suh et al. 2022: per scenario, the blend of the first-order and the
        antithetic zero-order estimate of the smoothed gradient, weighted by their empirical
        variances, with the robustness fallback to zero order), ``zero_order`` (antithetic
        Gaussian perturbations, forward runs only), ``trimmed`` (smoothed pathwise gradients, with
        the scenarios whose gradient norm exceeds ``trim_factor`` x the batch median left out of the
        step: variance control against the oscillating loops' huge pathwise derivatives), ``windowed``
        (truncated gradients, multiple shooting: the pathwise gradient of the same objective computed
        over ``windows`` short windows, each started from the closed-loop state that a forward run at
        the current point reached there, so no derivative chains through the whole horizon; biased:
        it drops the sensitivity of later windows to earlier ones, see :mod:`tuning.estimators`).
      samples: samples per scenario and step for the sampling estimators (``alpha_order`` and
        ``zero_order``: antithetic pairs, each pair 2 runs; ``alpha_order`` needs >= 2).
      alpha_conf: ``alpha_order``'s robustness check: the first-order weight is kept only while
        ``alpha |g1 - g0|`` is within ``alpha_conf`` standard errors of the difference
        (``sqrt(V0 + V1)``), else 0 (zero order alone).
      trim_factor: ``trimmed``: scenarios with gradient norm > trim_factor x median are left out.
      windows: ``windowed``: number of equal windows the training horizon is cut into (1: the pathwise
        gradient); it must divide the horizon's control steps (``train.duration / world.Ts``).
      grad_mode: how the ``z``-gradient is computed: ``reverse`` (``jax.grad`` through the
        checkpointed simulation), ``forward`` (``jax.jacfwd``, one tangent per tuned scalar) or
        ``auto`` (forward when at most :data:`FORWARD_MODE_MAX_SCALARS` scalars are tuned, else
        reverse). Same gradient to rounding. Measured on the robust batch with 6 scalars (``python -m
        tuning.bench``, medians of interleaved rounds, three runs of 2026-12-15's third stop): forward
        4.4-4.9x a forward pass, checkpointed reverse 5.7-6.6x, forward the cheaper in each run;
        reverse wins for many scalars (RBF centres and widths).
      eval_every: evaluate the exact-sign objective on the full training set
        every this many steps (monitoring, not counted in the simulation budget; 0: off).
      inject_nan_at: steps whose loss is replaced by NaN (fault injection for tests).
    """

    iterations: int = 60
    lr: float = 0.05
    schedule: str = "cosine"
    lr_final_frac: float = 0.1
    warmup: int = 0
    clip_norm: float = 1.0
    scenario_clip: float = 0.0
    guard: bool = False
    guard_tol: float = 0.0
    guard_shrink: float = 0.5
    guard_grow: float = 1.5
    guard_scale: float = 1.0
    radius_max: float = 1.0
    batch_size: int = 0
    resample_noise: bool = True
    boundary_start: float = 2e-6
    boundary_end: float = 1e-8
    smoothing_start: float | None = None
    smoothing_end: float | None = None
    estimator: str = "auto"
    samples: int = 4
    alpha_conf: float = 3.0
    trim_factor: float = 3.0
    windows: int = 4
    grad_mode: str = "auto"
    eval_every: int = 10
    max_consecutive_errors: int = 1000
    inject_nan_at: tuple[int, ...] = ()

    def check(self) -> None:
        w = "optimizer"
        _check_fields(self, w)
        _check_pos(w, "iterations", self.iterations, integer=True)
        _check_pos(w, "lr", self.lr)
        if self.lr > MAX_LR:
            raise ParameterError(f"optimizer.lr = {self.lr!r}; allowed: (0, {MAX_LR:g}] (a step in z: log-gain units)")
        _choice(w, "schedule", self.schedule, ("constant", "cosine", "exponential"))
        _check_pos(w, "lr_final_frac", self.lr_final_frac)
        _check_pos(w, "warmup", self.warmup, integer=True, allow_zero=True)
        _check_pos(w, "clip_norm", self.clip_norm)
        _check_pos(w, "scenario_clip", self.scenario_clip, allow_zero=True)
        _check_pos(w, "guard_tol", self.guard_tol, allow_zero=True)
        _check_pos(w, "guard_shrink", self.guard_shrink)
        _check_pos(w, "guard_grow", self.guard_grow)
        if not (isinstance(self.guard_scale, (int, float)) and not isinstance(self.guard_scale, bool)
                and 1.0 <= self.guard_scale <= 1e3):
            raise ParameterError(f"optimizer.guard_scale = {self.guard_scale!r}; allowed: a number in [1, 1000]")
        if self.guard_scale != 1.0 and not self.guard:
            raise ParameterError(f"optimizer.guard_scale = {self.guard_scale!r} needs optimizer.guard = true "
                                 "(the guard shrinks the step); allowed without the guard: 1")
        if not (isinstance(self.radius_max, (int, float)) and 0 < self.radius_max <= 1):
            raise ParameterError(f"optimizer.radius_max = {self.radius_max!r} must be in (0, 1]")
        _check_pos(w, "batch_size", self.batch_size, integer=True, allow_zero=True)
        _check_pos(w, "boundary_start", self.boundary_start, allow_zero=True)
        _check_pos(w, "boundary_end", self.boundary_end, allow_zero=True)
        if self.smoothing_start is not None:
            _check_pos(w, "smoothing_start", self.smoothing_start, allow_zero=True)
        if self.smoothing_end is not None:
            _check_pos(w, "smoothing_end", self.smoothing_end, allow_zero=True)
        if self.estimator not in ESTIMATORS:
            raise ParameterError(f"optimizer.estimator = {self.estimator!r} is not a known gradient estimator; "
                                 f"allowed: {list(ESTIMATORS)}")
        _check_pos(w, "samples", self.samples, integer=True)
        if self.estimator == "alpha_order" and self.samples < 2:
            raise ParameterError(f"optimizer.samples = {self.samples!r} must be >= 2 for estimator 'alpha_order' "
                                 "(the per-scenario variances need two antithetic pairs)")
        if self.estimator not in DETERMINISTIC and self.sigma_start <= 0:
            raise ParameterError(f"optimizer.smoothing_start = {self.sigma_start!r} must be > 0 for estimator "
                                 f"{self.estimator!r} (the std of its Gaussian offsets in z)")
        if self.estimator in ZERO_ORDER and self.sigma_end <= 0:
            raise ParameterError(f"optimizer.smoothing_end = {self.sigma_end!r} must be > 0 for estimator "
                                 f"{self.estimator!r} (its zero-order term divides by the std)")
        _check_pos(w, "alpha_conf", self.alpha_conf)
        if not (isinstance(self.trim_factor, (int, float)) and self.trim_factor >= 1):
            raise ParameterError(f"optimizer.trim_factor = {self.trim_factor!r} must be a number >= 1")
        if isinstance(self.windows, bool) or not isinstance(self.windows, int) or not 1 <= self.windows <= MAX_WINDOWS:
            raise ParameterError(f"optimizer.windows = {self.windows!r} must be an integer in [1, {MAX_WINDOWS}] "
                                 "(windows per training horizon of the 'windowed' estimator)")
        _choice(w, "grad_mode", self.grad_mode, ("auto", "reverse", "forward"))
        _check_pos(w, "eval_every", self.eval_every, integer=True, allow_zero=True)
        _check_pos(w, "max_consecutive_errors", self.max_consecutive_errors, integer=True)


    @property
    def sigma_start(self) -> float:
        """The smoothing std at the first step (``smoothing_start``; unset: 0 for ``pathwise``, else 0.3)."""
        if self.smoothing_start is not None:
            return float(self.smoothing_start)
        return 0.0 if self.estimator in DETERMINISTIC else DEFAULT_SMOOTHING[0]

    @property
    def sigma_end(self) -> float:
        if self.smoothing_end is not None:
            return float(self.smoothing_end)
        return 0.0 if self.estimator in DETERMINISTIC else DEFAULT_SMOOTHING[1]

    @property
    def smooth(self) -> bool:
        """Whether Gaussian offsets are drawn (a sampling estimator, or ``pathwise`` / ``windowed`` with legacy
        smoothing: one offset per scenario)."""
        return self.estimator not in DETERMINISTIC or self.sigma_start > 0 or self.sigma_end > 0

    @property
    def n_samples(self) -> int:
        """Offsets per scenario and step (1 for ``pathwise``)."""
        return 1 if self.estimator in DETERMINISTIC else int(self.samples)

    def batch_for(self, n: int) -> int:
        """Scenarios per step from a training set of ``n`` (``batch_size``; 0 or more than ``n``: all)."""
        b = self.batch_size
        return n if b in (0, None) or b >= n else int(b)

    def sims_per_step(self, batch: int) -> int:
        """Simulations (scenario runs) one step costs: the estimator's runs, plus the guard's (``auto``:
        those of ``pathwise``, in which its budget is given, :func:`tuning.auto.rough_recipe`)."""
        from .estimators import guard_runs_per_scenario, runs_per_scenario

        if self.estimator == "auto":
            return dataclasses.replace(self, estimator="pathwise").sims_per_step(batch)
        return batch * (runs_per_scenario(self) + (guard_runs_per_scenario(self) if self.guard else 0))


ESTIMATORS = ("auto", "pathwise", "smoothing", "alpha_order", "zero_order", "trimmed", "windowed")
CONCRETE_ESTIMATORS = ESTIMATORS[1:]  # what "auto" resolves to one of (tuning.auto), and a Tuner runs
DETERMINISTIC = ("auto", "pathwise", "windowed")  # no Gaussian offsets unless smoothing_start/end are set ("auto":
# until it resolves, tuning.auto)
ZERO_ORDER = ("alpha_order", "zero_order")  # built (in part) from value differences at offsets, not derivatives
MAX_WINDOWS = 10_000


def window_length(n_steps: int, windows: int) -> int:
    """Control steps per window of the ``windowed`` estimator: ``n_steps / windows``, which must be an integer.

    Raises :class:`jaxforce.ParameterError` naming ``optimizer.windows``, its value and the allowed values.
    """
    if isinstance(windows, bool) or not isinstance(windows, int) or not 1 <= windows <= n_steps or n_steps % windows:
        divisors = [d for d in range(1, n_steps + 1) if n_steps % d == 0]
        shown = divisors if len(divisors) <= 16 else divisors[:15] + ["...", divisors[-1]]
        raise ParameterError(f"optimizer.windows = {windows!r} does not cut the training horizon of {n_steps} control "
                             f"steps into equal windows; allowed: a divisor of {n_steps}: {shown}")
    return n_steps // windows
DEFAULT_SMOOTHING = (0.3, 0.05)  # std of the Gaussian offsets in z (log-gain units), first -> last step

# ``grad_mode = "auto"`` uses forward mode up to this many tuned scalars: its cost grows with the
# number of tangents (6 scalars: 4.4-4.9x a forward pass, against 5.7-6.6x for checkpointed reverse
# mode, medians of interleaved rounds in three runs of ``python -m tuning.bench``; docs/tuning.md).
FORWARD_MODE_MAX_SCALARS = 8


def count_scalars(z: dict) -> int:
    """Number of tuned scalars in a ``z`` dict (the reparametrised point; arrays count by size)."""
    return sum(int(np.size(v)) for v in z.values())


def uses_forward_mode(cfg: "OptimizerConfig", n_scalars: int) -> bool:
    """Whether the tuner differentiates in forward mode for ``n_scalars`` tuned scalars."""
    if cfg.grad_mode == "auto":
        return n_scalars <= FORWARD_MODE_MAX_SCALARS
    return cfg.grad_mode == "forward"


@dataclasses.dataclass(frozen=True)
class BaselineConfig:
    """Derivative-free baseline on the same objective, in the same ``z`` (so bounds are handled alike).

    Attributes:
      method: ``cmaes`` (pycma's ``cma.CMAEvolutionStrategy``, standard settings), ``random``
        (Gaussian samples around the best point so far) or ``none``.
      popsize: candidates per generation (each costs one batch of simulations); 0: pycma's
        default ``4 + floor(3 ln n)`` for ``n`` tuned scalars; ``cmaes`` needs 0 or >= 2.
      sigma0: initial step size in ``z`` (log space: 0.3 = about 35 %).
      budget: simulations (scenario runs) the baseline may use; 0: as many as the gradient
        tuner's run costs (``iterations x optimizer.sims_per_step``). Never exceeded: the baseline
        runs ``budget // (popsize x batch)`` whole generations.
    """

    method: str = "cmaes"
    popsize: int = 0
    sigma0: float = 0.3
    budget: int = 0

    def check(self) -> None:
        _check_fields(self, "baseline")
        _choice("baseline", "method", self.method, ("cmaes", "random", "none"))
        _check_pos("baseline", "popsize", self.popsize, integer=True, allow_zero=True)
        if self.method == "cmaes" and self.popsize == 1:  # pycma: "number of weights must be >= 2"
            raise ParameterError(f"baseline.popsize = {self.popsize!r} is too small for cmaes; allowed: 0 "
                                 "(pycma's default 4 + floor(3 ln n)) or an integer >= 2")
        _check_pos("baseline", "sigma0", self.sigma0)
        _check_pos("baseline", "budget", self.budget, integer=True, allow_zero=True)

    def population(self, n_scalars: int) -> int:
        """Candidates per generation: ``popsize`` or pycma's default for ``n_scalars``."""
        return int(self.popsize) if self.popsize else 4 + int(3 * math.log(n_scalars))


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    name: str = "tuning run"
    seed: int = 0
    dtype: str = "float64"
    controller: str = "proposed"
    start_params: str = ""
    params: tuple = ("gains.mu", "gains.alpha", "gains.beta", "rbf.kappa", "smc.rho", "smc.theta")
    bounds: dict = dataclasses.field(default_factory=dict)
    transforms: dict = dataclasses.field(default_factory=dict)
    rbf_box: tuple = ()
    train: ScenarioConfig = ScenarioConfig()
    heldout: ScenarioConfig = ScenarioConfig(membranes=("two_layer",), n_sampled=4, membrane_seed=1, seeds=(100, 101))
    objective: ObjectiveConfig = ObjectiveConfig()
    optimizer: OptimizerConfig = OptimizerConfig()
    baseline: BaselineConfig = BaselineConfig()
    out_dir: str = "tuning/results/run"
    checkpoint_every: int = 10

    def param_entries(self) -> list[dict]:
        out = []
        for n in self.params:
            e = {"name": n}
            if n in self.transforms:
                e["transform"] = self.transforms[n]
            if n in self.bounds:
                b = self.bounds[n]
                if not (isinstance(b, (list, tuple)) and len(b) == 2):
                    raise ParameterError(f"tune.bounds.{n} = {b!r} must be a pair [lo, hi] (each a number or an "
                                         "array broadcastable to the parameter)")
                e["lo"], e["hi"] = bound_value(n, "lo", b[0]), bound_value(n, "hi", b[1])
            out.append(e)
        for table in ("bounds", "transforms"):
            extra = sorted(set(getattr(self, table)) - set(self.params))
            if extra:
                raise ParameterError(f"tune.{table} names parameters not in tune.params: {extra}")
        return out

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def batch_size(self) -> int:
        """Scenarios per step (``optimizer.batch_size``, 0 or more than the set: all)."""
        return self.optimizer.batch_for(self.train.size())

    def gradient_sims(self) -> int:
        """Simulations the gradient tuner's whole run costs."""
        return self.optimizer.iterations * self.optimizer.sims_per_step(self.batch_size())

    def baseline_budget(self) -> int:
        return int(self.baseline.budget) if self.baseline.budget else self.gradient_sims()

    def generation_sims(self, n_scalars: int) -> int:
        """Simulations one baseline generation costs: its population for ``n_scalars`` x the batch."""
        return self.baseline.population(n_scalars) * self.batch_size()


def _tup(v: Any, nested: bool = False) -> Any:
    """A TOML array as a tuple (``nested``: its array elements too); anything else unchanged, for the checks
    to refuse (a string is never split into characters)."""
    if not isinstance(v, list):
        return v
    return tuple(tuple(x) if nested and isinstance(x, list) else x for x in v)


def _table(where: str, name: str, v: Any) -> dict:
    """A TOML table (a dict), copied; anything else is refused."""
    if not isinstance(v, dict):
        raise ParameterError(f"{where}.{name} = {v!r} must be a table ([{where}.{name}]: one key per parameter); "
                             f"allowed: a table, not a {type(v).__name__}")
    return dict(v)


def _sub(cls, data: Any, where: str, default=None):
    if data is None:
        return default if default is not None else cls()
    if not isinstance(data, dict):
        raise ParameterError(f"[{where}] must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ParameterError(f"[{where}]: unknown key(s) {unknown}; allowed: {sorted(fields)}")
    base = default if default is not None else cls()
    kw = {k: _tup(v) for k, v in data.items()}
    return dataclasses.replace(base, **kw)


_TOP = {"name", "seed", "dtype", "controller", "start_params", "tune", "train", "heldout", "objective",
        "optimizer", "baseline", "output"}


def _located(path):
    """A shipped ``start_params`` path found from any working directory (:func:`tuning.shipped.locate`)."""
    return str(locate(path)) if isinstance(path, str) and path else path


def from_dict(data: dict, *, baseline: bool = True) -> TuneConfig:
    """Build and check a :class:`TuneConfig` (raises :class:`jaxforce.ParameterError`); ``baseline``: see
    :func:`check`."""
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise ParameterError(f"config: unknown key(s) {unknown}; allowed: {sorted(_TOP)}")
    tune = data.get("tune", {})
    allowed = ["bounds", "params", "rbf_box", "transforms"]
    if not isinstance(tune, dict):
        raise ParameterError(f"config: tune = {tune!r} must be a table; allowed keys: {allowed}")
    if set(tune) - set(allowed):
        hint = " (start_params is a top-level key)" if "start_params" in tune else ""
        raise ParameterError(f"config [tune]: unknown key(s) {sorted(set(tune) - set(allowed))}{hint}; allowed: {allowed}")
    out = data.get("output", {})
    if set(out) - {"dir", "checkpoint_every"}:
        raise ParameterError(f"config [output]: unknown key(s) {sorted(set(out) - {'dir', 'checkpoint_every'})}")
    d = TuneConfig()
    cfg = TuneConfig(
        name=str(data.get("name", d.name)),
        seed=data.get("seed", d.seed),
        dtype=data.get("dtype", d.dtype),
        controller=data.get("controller", d.controller),
        start_params=_located(data.get("start_params", d.start_params)),
        params=_tup(tune.get("params", d.params)),
        bounds=_table("tune", "bounds", tune.get("bounds", {})),
        transforms=_table("tune", "transforms", tune.get("transforms", {})),
        rbf_box=_tup(tune.get("rbf_box", ()), nested=True),
        train=_sub(ScenarioConfig, data.get("train"), "train"),
        heldout=_sub(ScenarioConfig, data.get("heldout"), "heldout", d.heldout),
        objective=_sub(ObjectiveConfig, data.get("objective"), "objective"),
        optimizer=_sub(OptimizerConfig, data.get("optimizer"), "optimizer"),
        baseline=_sub(BaselineConfig, data.get("baseline"), "baseline"),
        out_dir=out.get("dir", d.out_dir),
        checkpoint_every=out.get("checkpoint_every", d.checkpoint_every),
    )
    check(cfg, baseline=baseline)
    return cfg


def check(cfg: TuneConfig, *, baseline: bool = True) -> Reparam:
    """Every Python-time check; returns the :class:`Reparam` (so unknown names fail here).

    ``baseline=False`` where no baseline runs (``--per-scenario``, ``--check-grad``,
    :func:`tuning.batched.tune_batched`): its budget is then not checked against one generation.
    """
    _check_fields(cfg, "config", names={"out_dir": "output.dir", "checkpoint_every": "output.checkpoint_every",
                                             "params": "tune.params", "rbf_box": "tune.rbf_box"})
    if cfg.seed < 0:
        raise ParameterError(f"config.seed = {cfg.seed!r} must be an integer >= 0")
    if not cfg.out_dir:
        raise ParameterError("output.dir = ''; allowed: a folder path")
    _choice("config", "dtype", cfg.dtype, ("float32", "float64"))
    for n in cfg.params:
        if not isinstance(n, str):
            raise ParameterError(f"tune.params: {n!r} must be a parameter path (a string, e.g. \"gains.mu\")")
    for name in ("bounds", "transforms"):
        _table("tune", name, getattr(cfg, name))
    cfg.train.check("train")
    cfg.heldout.check("heldout")
    cfg.objective.check()
    cfg.optimizer.check()
    if cfg.optimizer.estimator == "windowed":  # the windows cut the training horizon (as make_objective counts it)
        window_length(max(1, int(round(cfg.train.duration / jaxforce.world(cfg.train.world).Ts))), cfg.optimizer.windows)
    cfg.baseline.check()
    _check_pos("output", "checkpoint_every", cfg.checkpoint_every, integer=True)
    rp = build_reparam(cfg)
    if baseline and cfg.baseline.method != "none":
        from .baseline import generations

        field = "baseline.budget" if cfg.baseline.budget else "baseline.budget (0: the gradient tuner's simulations)"
        generations(cfg.baseline_budget(), cfg.baseline.population(count_scalars(rp.init())), cfg.batch_size(),
                    cfg.baseline.method, field)
    return rp


def _check_shapes(default: Any, params: Any, where: str) -> None:
    """Every array leaf of ``params`` has the shape of the controller's default, except the number of RBF
    centres (``centres (n, 3)`` with ``widths (n,)``)."""
    from .reparam import leaf_paths

    want, got = leaf_paths(default), leaf_paths(params)
    for path, v in got.items():
        if path not in want:
            continue
        ws, gs = np.shape(want[path]), np.shape(v)
        if path.endswith("centres") and len(gs) == 2 and gs[1:] == ws[1:] and gs[0] >= 1:
            continue
        if path.endswith("widths") and len(gs) == 1 and "rbf.centres" in got:
            if gs[0] == np.shape(got[path.rsplit(".", 1)[0] + ".centres"])[0]:
                continue
        if gs != ws:
            raise ParameterError(f"{where}: {path} has shape {gs}; allowed: shape {ws}")


def start_params(cfg: TuneConfig):
    """``(controller object, start parameters)``."""
    ctrl = jaxforce.controller(cfg.controller)
    if cfg.start_params:
        from jaxforce.io import load_params

        _, params = load_params(cfg.start_params, expect=cfg.controller)
        _check_shapes(ctrl.default_params(), params, f"start_params {str(cfg.start_params)!r}")
    else:
        params = ctrl.default_params()
    return ctrl, params


# The normalised RBF input box (chi / scale), lo and hi per coordinate (x, x', F'): tuned centres stay
# inside it (bounded identity transform); the default 3x3x3 grid spans [0, 1] x [-1, 1] x [-1, 1].
DEFAULT_RBF_BOX = ((-0.5, -1.5, -1.5), (1.5, 1.5, 1.5))


def rbf_box(cfg: TuneConfig) -> tuple[np.ndarray, np.ndarray]:
    box = cfg.rbf_box or DEFAULT_RBF_BOX
    try:
        a = np.asarray(box, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (2, 3) or not np.all(np.isfinite(a)) or not np.all(a[0] < a[1]):
        raise ParameterError(f"tune.rbf_box = {cfg.rbf_box!r}; allowed: [[lo_x, lo_v, lo_dF], [hi_x, hi_v, hi_dF]] "
                             "with finite lo < hi (normalised chi units)")
    return a[0], a[1]


# Leaves the tuner sets itself at every step, so tuning them would change nothing: path -> why.
NOT_TUNABLE = {"smc.boundary": "the tuner overwrites it every step with the annealed SMC boundary layer "
                               "(optimizer.boundary_start -> boundary_end) and certifies with boundary 0"}


def check_tunable(path: str) -> None:
    """Refuse a tuned path of :data:`NOT_TUNABLE`."""
    if path in NOT_TUNABLE:
        raise ParameterError(f"tune.params: {path!r} cannot be tuned: {NOT_TUNABLE[path]}; allowed: any other "
                             "parameter (set optimizer.boundary_start/boundary_end for the boundary layer)")


def check_centre_bounds(name: str, lo: Any, hi: Any, box_lo: np.ndarray, box_hi: np.ndarray, shape: tuple) -> None:
    """User bounds of tuned RBF centres (normalised chi units) lie within the RBF input box, so no centre
    can leave it (:func:`rbf_box`)."""
    blo, bhi = (np.broadcast_to(np.asarray(b, dtype=float), shape) for b in (lo, hi))
    out = (blo < box_lo) | (bhi > box_hi)
    if np.any(out):
        i = int(np.flatnonzero(np.any(out, axis=-1) if out.ndim == 2 else out)[0])
        raise ParameterError(
            f"tune.bounds.{name} lets centre {i} leave the RBF input box: bounds [{np.round(blo[i], 6).tolist()}, "
            f"{np.round(bhi[i], 6).tolist()}]; allowed: within tune.rbf_box lo = {box_lo.tolist()}, "
            f"hi = {box_hi.tolist()}")


def build_reparam(cfg: TuneConfig) -> Reparam:
    from .reparam import get_path, resolve_path

    _, params = start_params(cfg)
    entries = cfg.param_entries()
    for e in entries:
        path = resolve_path(params, e["name"])
        check_tunable(path)
        shape = np.shape(get_path(params, path))
        for side in ("lo", "hi"):
            if side in e:
                check_bound_shape(e["name"], side, e[side], shape)
        if not path.endswith("centres"):
            continue
        lo, hi = rbf_box(cfg)
        c = np.asarray(get_path(params, path), dtype=float)
        outside = np.flatnonzero(np.any((c <= lo) | (c >= hi), axis=-1)) if c.ndim == 2 else []
        if len(outside):
            i = int(outside[0])
            raise ParameterError(
                f"tune: {path}[{i}] = {np.round(c[i], 6).tolist()} is outside the RBF input box "
                f"(tune.rbf_box, strictly inside) lo = {lo.tolist()}, hi = {hi.tolist()}; "
                f"{len(outside)} of {c.shape[0]} centres are outside")
        if "lo" not in e:
            e["lo"] = np.broadcast_to(lo, c.shape).tolist()
            e["hi"] = np.broadcast_to(hi, c.shape).tolist()
            e.setdefault("transform", "identity")
        else:
            check_centre_bounds(e["name"], e["lo"], e["hi"], lo, hi, c.shape)
    return Reparam.build(params, entries)


def load(path: str | Path, overrides: dict | None = None, *, baseline: bool = True) -> TuneConfig:
    """Read a TOML config; ``overrides`` (nested dict) is merged on top (CLI flags); ``baseline=False``
    where no baseline runs (:func:`check`)."""
    p = locate(path)
    data = read_mapping(p, "config")
    if isinstance(data.get("baseline"), dict):  # checked as written, even where --no-baseline replaces its method
        _sub(BaselineConfig, data["baseline"], "baseline").check()
    for k, v in (overrides or {}).items():
        if isinstance(v, dict):
            data.setdefault(k, {}).update(v)
        else:
            data[k] = v
    return from_dict(data, baseline=baseline)
