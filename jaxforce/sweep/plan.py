"""A validated sweep: :func:`plan` checks everything that can be wrong before anything compiles."""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import numpy as np

from ..validation import ParameterError
from . import memory, targets as T
from .config import SweepConfig
from .design import Design, build_design


class SweepWarning(UserWarning):
    """A sweep setting was adjusted (the chunk shrunk to fit memory), or points are suspect (non-Hurwitz gains)."""


@dataclasses.dataclass(frozen=True)
class SweepPlan:
    """A validated sweep, ready to run (built by :func:`plan`; nothing is compiled yet).

    Attributes:
      config: the :class:`SweepConfig`.
      design: the points.
      targets: per design column, where it goes.
      controllers: ``((name, controller, params), ...)``.
      world, reference: the base world and reference every point modifies.
      n_steps: control steps per run.
      options: :class:`jaxforce.SimOptions` of every run.
      chunk_size: points per compiled call (a multiple of ``n_devices``).
      n_devices: devices a chunk is split over.
      bytes_per_point: the memory estimate behind ``chunk_size``.
      notes: adjustments and warnings, also written to the manifest.
    """

    config: SweepConfig
    design: Design
    targets: tuple[T.Target, ...]
    controllers: tuple[tuple[str, Any, Any], ...]
    world: Any
    reference: Any
    n_steps: int
    options: Any
    chunk_size: int
    n_devices: int
    bytes_per_point: int
    notes: tuple[str, ...]


def load_world(preset: str, membrane: str):
    """The base world: a world preset with a membrane preset or membrane file (as ``jaxforce simulate``)."""
    from ..io import load_membrane as read_membrane  # the one membrane-file reader
    from ..world.presets import world

    return world(preset).replace(membrane=read_membrane(membrane))


def load_controllers(cfg: SweepConfig) -> tuple[tuple[str, Any, Any], ...]:
    """``((name, controller, params), ...)``: defaults, or the parameter file given for the controller."""
    from ..controllers import controller
    from ..io import load_params

    files = dict(cfg.params_files)
    out: list[tuple[str, Any, Any]] = []
    for name in dict.fromkeys(cfg.controllers):
        ctrl = controller(name)
        if ctrl.name in [c[0] for c in out]:
            continue
        path = files.get(ctrl.name, files.get(name))
        if path is not None:
            _, params = load_params(path, expect=ctrl.name)
        else:
            params = ctrl.default_params()
        out.append((ctrl.name, ctrl, params))
    unknown = set(files) - {c[0] for c in out} - set(cfg.controllers)
    if unknown:
        raise ParameterError(f"sweep: parameter files given for controllers not in the sweep: {sorted(unknown)}")
    return tuple(out)


def _check_points(design: Design, targets, world, reference, ctrls, x0, duration: float, ranges=()) -> None:
    """Range-check the design by building concrete objects at the extreme points of every axis, each with a
    start inside the stage travel and a reference that is not 0 N everywhere (``duration``, s). A sampled
    range is checked at its two ends (the first point with that column at ``lo`` and at ``hi``), not only
    at the draws, so that a range reaching outside what the world accepts is refused whatever the sample
    (the ends against ``PHYSICAL_LIMITS`` are checked earlier, by ``targets.check_range_limits``)."""
    from ..reference import check_nonzero
    from ..world.presets import check_start

    T.check_limits(targets, design.values)
    names = [t.name for t in targets]
    if "membrane.a_hc" in names and "membrane.gamma" in names:
        raise ParameterError("sweep: membrane.a_hc sets gamma; do not sweep membrane.gamma with it")
    idx = {0}
    for j in range(design.values.shape[1]):
        idx.update((int(np.argmin(design.values[:, j])), int(np.argmax(design.values[:, j]))))
    rows = [design.values[i] for i in sorted(idx)]
    for r in ranges:
        if r.name in design.names and design.n:
            j = design.names.index(r.name)
            for end in (r.lo, r.hi):
                row = np.array(design.values[0], dtype=np.float64)
                row[j] = end
                rows.append(row)
    for values in rows:
        row = [np.float64(v) for v in values]
        for name, _, params in ctrls:
            try:
                w, _, r, x = T.apply_point(targets, row, world, params, reference, x0)
                check_start(w, x)
                check_nonzero(r, duration, float(w.Ts))
            except ParameterError as exc:
                point = ", ".join(f"{t.name}={v:g}" for t, v in zip(targets, row))
                raise ParameterError(f"sweep point ({point}) for {name!r}: {exc}") from None


def hurwitz_column(design: Design, targets, params: Any) -> np.ndarray:
    """Property 1 per point (1/0), vectorised over the swept feedback gains; -1 where the controller has none."""
    from ..controllers import hurwitz
    from ..paths import leaf_paths

    have = leaf_paths(params)
    if not all(f"gains.{g}" in have for g in ("mu", "alpha", "beta")):
        return np.full(design.n, -1, dtype=np.int64)
    g = {f: T.column(targets, design.values, params, f"gains.{f}") for f in ("mu", "alpha", "beta")}
    return np.asarray(hurwitz(type("Gains", (), g)), dtype=np.int64).reshape(design.n)


def plan(config: SweepConfig, *, n_devices: int | None = None) -> SweepPlan:
    """Validate ``config`` and build the design; everything that can be wrong is reported here.

    Warns (:class:`SweepWarning`, also in ``notes``) when the chunk is shrunk
    to fit memory and when points have feedback gains that fail Property 1
    (they are simulated, marked ``hurwitz = 0`` and never pass).

    Raises:
      ParameterError: a bad design or parameter name, a parameter a controller
        does not have, a value outside its physical range, a non-number in a
        parameter or membrane file, a dtype that does not match
        ``jax_enable_x64``, a design whose table does not fit host memory, or
        a chunk that does not fit with ``too_large="refuse"``.
    """
    import jax

    from ..reference import Reference
    from ..simulate import SimOptions, n_steps_for

    cfg = config
    x64 = bool(jax.config.jax_enable_x64)
    if (cfg.dtype == "float64") != x64:
        raise ParameterError(
            f"sweep: dtype {cfg.dtype} needs jax_enable_x64={cfg.dtype == 'float64'} (it is {x64}); "
            "the CLI sets it from --dtype, library users call jax.config.update('jax_enable_x64', ...) first"
        )
    world = load_world(cfg.world, cfg.membrane)
    reference = Reference(peak=cfg.peak, freq=cfg.freq, offset=cfg.offset, kind="sinusoid")
    options = SimOptions(record=False, force_limit=cfg.force_limit, effort_window=cfg.effort_window, status=cfg.status)
    n_steps = n_steps_for(cfg.duration, world)
    ctrls = load_controllers(cfg)
    T.check_range_limits(cfg.ranges)
    design = build_design(cfg, check_size=lambda n: memory.check_table(n, len(ctrls)))
    params_by = {n: p for n, _, p in ctrls}
    targets = tuple(T.resolve(n, world, reference, params_by) for n in design.names)
    _check_points(design, targets, world, reference, ctrls, cfg.x0, cfg.duration, cfg.ranges)
    names = [t.name for t in targets]
    if cfg.heatmap is not None:
        for h in cfg.heatmap:
            if h == "seed":
                raise ParameterError(f"sweep: heatmap axis 'seed': the noise seed is not a heatmap axis; allowed: "
                                     f"a parameter axis, {names}")
            if h not in names:
                raise ParameterError(f"sweep: heatmap axis {h!r} is not an axis of this sweep; axes: {names}")

    notes = []
    for name, _, params in ctrls:
        hz = hurwitz_column(design, targets, params)
        if np.any(hz == 0):
            notes.append(f"WARNING: {int((hz == 0).sum())} of {design.n} points of {name!r} have feedback gains that "
                         "fail Property 1 (Hurwitz); they are simulated anyway, marked hurwitz = 0, and never pass")
            warnings.warn(notes[-1], SweepWarning, stacklevel=2)

    ndev = n_devices or len(jax.devices())
    bpp = memory.bytes_per_point(n_steps, 8 if cfg.dtype == "float64" else 4, any(t.tree == "reference" for t in targets))
    limit = memory.available_memory() if cfg.memory_limit is None else float(cfg.memory_limit)
    on_cpu = jax.local_devices()[0].platform == "cpu"
    asked = -(-min(cfg.chunk_size, design.n) // ndev) * ndev  # split evenly over the devices
    fit = memory.fit_chunk(asked, bpp, limit, ndev, on_cpu, n_steps, cfg.too_large == "refuse")
    if fit.note:
        notes.append(fit.note)
        warnings.warn(fit.note, SweepWarning, stacklevel=2)
    chunk = fit.chunk
    return SweepPlan(cfg, design, targets, ctrls, world, reference, n_steps, options, chunk, ndev, bpp, tuple(notes))
