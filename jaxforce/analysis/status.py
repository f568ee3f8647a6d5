"""Run statuses: divergence, and the diagnoses of runs that finish but do not control the force.

Every run ends with one status code (:data:`STATUS_NAMES`) and the step at
which that condition began (``-1`` for ``ok``):

* **diverged** (the run stops: state frozen, sums stop at that step):
  ``1`` non-finite state, ``2`` ``|F|`` above ``SimOptions.force_limit``;
* **diagnosed** (the run continues to the end; the code names what went wrong):
  ``3`` ``limit_cycle``, ``4`` ``contact_lost``, ``5`` ``saturated``,
  ``6`` ``large_error``;
* ``0`` ``ok``: none of the above.

The detectors are a handful of scalar updates per control step
(:func:`update`), carried in the scan with no trajectory memory, and one
decision after it (:func:`classify`). Thresholds are :class:`StatusThresholds`
(docs/statuses.md); force thresholds are relative to the reference's peak
``F_scale = max(max_k |F_d(t_k)|, scale_floor)`` so that they mean the same for
any reference amplitude (``F_scale = 0.2 N`` for the paper's sinusoid).

Detectors (``e = F_d - F`` with the true force ``F``, ``u`` the input applied
over the period, before the drive's ``q``):

* ``limit_cycle``: a sustained oscillation of ``e`` up to the end of the run.
  A Schmitt trigger with band ``+-cycle_band F_scale`` counts *swings* (``e``
  crossing from below ``-band`` to above ``+band`` or back, so noise inside the
  band never counts). The run is cut into blocks of ``cycle_window`` seconds
  aligned to its end; a block oscillates when it holds at least
  ``max(2, cycle_rate * cycle_window)`` swings. The run has a limit cycle when
  its final block oscillates; the onset is the first swing of the earliest
  block of the unbroken streak of oscillating blocks that ends the run.
* ``contact_lost``: ``F = 0`` while ``F_d > contact_force F_scale`` for more than
  ``contact_time`` seconds in one stretch; onset: the first step of the first
  such stretch.
* ``saturated``: ``|u| >= u_max`` (the drive's saturation,
  :func:`jaxforce.world.drive.drive_output`) on more than ``saturation_share``
  of the run's steps; onset: the first saturated step.
* ``large_error``: none of the three above, yet MaxAE ``> large_error F_scale``
  (the "no false ok" guarantee: with the defaults no run whose MaxAE exceeds
  the reference's peak is ``ok``); onset: the first step above it.

When several detectors fire the code is the first of ``contact_lost``,
``limit_cycle``, ``saturated``, ``large_error`` (the needle leaving the tissue
makes the rest moot; an oscillation that hits the drive's rail is a limit
cycle, a drive pinned at its rail without oscillating is saturated); every
detector's own verdict is in :class:`Diagnosis`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Iterable, Mapping, NamedTuple

import jax.numpy as jnp
from jax import Array

from ..validation import ParameterError, check_range, field_overrides

OK, NONFINITE, BOUND, LIMIT_CYCLE, CONTACT_LOST, SATURATED, LARGE_ERROR = range(7)
STATUS_NAMES = {
    OK: "ok",
    NONFINITE: "non-finite state",
    BOUND: "force above force_limit",
    LIMIT_CYCLE: "limit_cycle",
    CONTACT_LOST: "contact_lost",
    SATURATED: "saturated",
    LARGE_ERROR: "large_error",
}
"""Status code -> name, for every code a run can end with."""
DIVERGED_CODES = (NONFINITE, BOUND)
DIAGNOSED_CODES = (LIMIT_CYCLE, CONTACT_LOST, SATURATED, LARGE_ERROR)


def is_diverged(code):
    """Elementwise: the run diverged (codes 1, 2). Works on ints, numpy and JAX arrays."""
    return (code == NONFINITE) | (code == BOUND)


def is_diagnosed(code):
    """Elementwise: the run finished but a detector fired (codes 3-6)."""
    return (code >= LIMIT_CYCLE) & (code <= LARGE_ERROR)


@dataclasses.dataclass(frozen=True)
class StatusThresholds:
    """Thresholds of the status detectors (static, hashable: part of ``SimOptions``).

    Force thresholds are fractions of ``F_scale`` (module docstring). See
    docs/statuses.md for the reasoning behind each default.

    Attributes:
      cycle_window: length of the blocks the limit-cycle detector judges, s
        (the final block is the run's last ``cycle_window`` seconds).
      cycle_band: half-width of the Schmitt trigger's band, fraction of
        ``F_scale`` (0.1: 0.02 N for the paper's reference, its pass criterion
        MaxAE <= 10 %); at most ``large_error``.
      cycle_rate: swings per second for a block to oscillate (10: an
        oscillation of 5 Hz or faster; the error of a loop that merely lags a
        reference of f Hz swings 2 f times a second).
      contact_force: ``F_d`` above this fraction of ``F_scale`` counts for the
        contact-loss detector (below it a zero force is fine); in ``[0, 1)``.
      contact_time: a stretch of ``F = 0`` longer than this is contact loss, s.
      saturation_share: fraction of the run's steps at ``|u| >= u_max`` above
        which the run is saturated; in ``[0, 1]``.
      large_error: MaxAE above this fraction of ``F_scale`` is never ``ok``.
      scale_floor: smallest ``F_scale``, N (a zero reference would otherwise
        make every threshold zero).
    """

    cycle_window: float = 1.0  # s
    cycle_band: float = 0.1  # x F_scale
    cycle_rate: float = 10.0  # swings / s
    contact_force: float = 0.1  # x F_scale
    contact_time: float = 0.1  # s
    saturation_share: float = 0.1  # of the steps
    large_error: float = 1.0  # x F_scale
    scale_floor: float = 0.01  # N

    def __post_init__(self):
        w = "StatusThresholds"
        check_range(w, "cycle_window", self.cycle_window, 0.0, 1e5, lo_open=True)
        check_range(w, "large_error", self.large_error, 0.0, 1e6, lo_open=True)
        if not self.cycle_band > 0:  # (NaN too) the band is bounded by large_error below, so say so here
            raise ParameterError(f"{w}.cycle_band = {self.cycle_band!r} is outside the allowed range "
                                 f"(0, large_error = {self.large_error!r}]")
        if self.cycle_band > self.large_error:  # swapped: an oscillation band wider than "no tracking at all"
            raise ParameterError(f"{w}.cycle_band = {self.cycle_band!r} is above {w}.large_error = {self.large_error!r} "
                                 f"(swapped?); allowed range (0, large_error = {self.large_error!r}]")
        check_range(w, "cycle_rate", self.cycle_rate, 0.0, 1e6, lo_open=True)
        check_range(w, "contact_force", self.contact_force, 0.0, 1.0, hi_open=True)
        check_range(w, "contact_time", self.contact_time, 0.0, 1e5)
        check_range(w, "saturation_share", self.saturation_share, 0.0, 1.0)
        check_range(w, "scale_floor", self.scale_floor, 0.0, 1e6, lo_open=True)


THRESHOLD_FIELDS = tuple(f.name for f in dataclasses.fields(StatusThresholds))
"""The fields of :class:`StatusThresholds`, in their order."""


def thresholds_from(mapping: Mapping[str, Any], where: str = "status") -> StatusThresholds:
    """:class:`StatusThresholds` from ``{field: number}`` (a TOML ``[status]`` table, or the CLI's
    ``--status KEY=VALUE`` flags via :func:`parse_items`); unset fields keep their defaults.

    Raises :class:`jaxforce.ParameterError` (one line: the field, the value, the allowed range or
    names) on an unknown field, a value that is not a number, or one out of range (negative,
    ``cycle_band`` above ``large_error``, ...), before anything compiles."""
    if not isinstance(mapping, Mapping):
        raise ParameterError(f"{where} = {mapping!r} must be a table of status thresholds; allowed: {list(THRESHOLD_FIELDS)}")
    unknown = sorted(set(mapping) - set(THRESHOLD_FIELDS))
    if unknown:
        raise ParameterError(f"{where}: unknown status threshold(s) {unknown}; allowed: {list(THRESHOLD_FIELDS)}")
    kw = {}
    for k, v in mapping.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ParameterError(f"{where}.{k} = {v!r} must be a finite number (docs/statuses.md)")
        kw[k] = float(v)
    return StatusThresholds(**kw)


def parse_items(items: Iterable[str], where: str = "--status") -> dict[str, float]:
    """``["cycle_band=0.05", ...]`` -> ``{"cycle_band": 0.05, ...}`` (values checked by :func:`thresholds_from`)."""
    return field_overrides(items, StatusThresholds, where)


class Limits(NamedTuple):
    """The thresholds of one run in the loop's units (built by :func:`limits`)."""

    band: Array  # N, Schmitt-trigger half-width
    contact_F: Array  # N
    large: Array  # N
    u_max: Array  # V, the drive's saturation
    share: float  # saturation_share
    n_win: int  # steps per limit-cycle block (structure)
    offset: int  # n_steps % n_win: blocks end at steps k with (k - offset + 1) % n_win == 0
    min_swings: int  # swings for a block to oscillate
    n_contact: int  # steps of F = 0 that a stretch must exceed


def limits(th: StatusThresholds, F_d_samples: Array, u_max: Array, Ts: float, n_steps: int) -> Limits:
    """:class:`Limits` for a run of ``n_steps`` steps of ``Ts`` s with reference samples ``F_d_samples`` N."""
    scale = jnp.maximum(jnp.max(jnp.abs(F_d_samples)), th.scale_floor)
    n_win = max(1, min(n_steps, int(round(th.cycle_window / Ts))))
    return Limits(
        band=th.cycle_band * scale,
        contact_F=th.contact_force * scale,
        large=th.large_error * scale,
        u_max=u_max,
        share=th.saturation_share,
        n_win=n_win,
        offset=n_steps % n_win,
        min_swings=max(2, math.ceil(th.cycle_rate * n_win * Ts - 1e-9)),
        n_contact=int(round(th.contact_time / Ts)),
    )


class Watch(NamedTuple):
    """The detectors' carried state: scalars (int32 steps, ``-1`` = none yet)."""

    side: Array  # int32: -1 / +1 the side of the band e last left, 0 before it first did
    blk_swings: Array  # int32: swings in the current block
    blk_first: Array  # int32: step of the current block's first swing
    cycle_since: Array  # int32: onset of the streak of oscillating blocks up to the last block end
    lost_since: Array  # int32: first step of the current stretch without contact
    lost_step: Array  # int32: first step of the first stretch longer than contact_time
    n_sat: Array  # float: steps with |u| >= u_max
    sat_step: Array  # int32: first such step
    large_step: Array  # int32: first step with |e| > large


def init(dtype) -> Watch:
    """The detectors before the first step (``dtype``: the run's float dtype)."""
    none = jnp.int32(-1)
    zero = jnp.int32(0)
    return Watch(zero, zero, none, none, none, none, jnp.zeros((), dtype), none, none)


def update(w: Watch, lim: Limits, live: Array, k: Array, e: Array, F: Array, F_d: Array, u: Array) -> Watch:
    """The detectors after control step ``k`` (int32).

    Args:
      w: state before the step.
      lim: thresholds (:func:`limits`).
      live: the run has not diverged (nothing is counted after a divergence).
      k: step index.
      e: force error ``F_d - F``, N.
      F: true contact force, N.
      F_d: reference, N.
      u: input applied over the period (before ``q``), V.
    """
    neg = jnp.int32(-1)
    # limit cycle: Schmitt trigger on e, swings counted per block
    side = jnp.where(e >= lim.band, 1, jnp.where(e <= -lim.band, -1, w.side)).astype(jnp.int32)
    swing = live & (side != w.side) & (w.side != 0)
    swings = w.blk_swings + swing.astype(jnp.int32)
    first = jnp.where(swing & (w.blk_first < 0), k, w.blk_first)
    end = live & ((k - lim.offset + 1) % lim.n_win == 0)
    osc = swings >= lim.min_swings
    since = jnp.where(end, jnp.where(osc, jnp.where(w.cycle_since < 0, first, w.cycle_since), neg), w.cycle_since)
    # contact loss: one stretch of F = 0 while F_d asks for force
    out = live & (F <= 0.0) & (F_d > lim.contact_F)
    lost_since = jnp.where(out, jnp.where(w.lost_since < 0, k, w.lost_since), neg)
    long = out & (k - lost_since + 1 > lim.n_contact)
    # saturation and large error
    sat = live & (jnp.abs(u) >= lim.u_max)
    big = live & (jnp.abs(e) > lim.large)
    return Watch(
        side=jnp.where(live, side, w.side),
        blk_swings=jnp.where(end, 0, swings).astype(jnp.int32),
        blk_first=jnp.where(end, neg, first).astype(jnp.int32),
        cycle_since=since.astype(jnp.int32),
        lost_since=lost_since.astype(jnp.int32),
        lost_step=jnp.where(long & (w.lost_step < 0), lost_since, w.lost_step).astype(jnp.int32),
        n_sat=w.n_sat + sat.astype(w.n_sat.dtype),
        sat_step=jnp.where(sat & (w.sat_step < 0), k, w.sat_step).astype(jnp.int32),
        large_step=jnp.where(big & (w.large_step < 0), k, w.large_step).astype(jnp.int32),
    )


class Diagnosis(NamedTuple):
    """Each detector's own verdict (all may hold at once; the status code picks one).

    Attributes:
      limit_cycle, contact_lost, saturated, large_error: bool.
      limit_cycle_step, contact_lost_step, saturated_step, large_error_step:
        int32 onset step, ``-1`` where the detector did not fire.
      saturated_share: fraction of the counted steps at ``|u| >= u_max``.
    """

    limit_cycle: Array
    contact_lost: Array
    saturated: Array
    large_error: Array
    limit_cycle_step: Array
    contact_lost_step: Array
    saturated_step: Array
    large_error_step: Array
    saturated_share: Array


def diagnose(w: Watch, lim: Limits, n_counted: Array) -> Diagnosis:
    """Every detector's verdict after the last step (``n_counted``: steps counted, float)."""
    share = jnp.where(n_counted > 0, w.n_sat / jnp.where(n_counted > 0, n_counted, 1.0), 0.0)
    lc, cl, le = w.cycle_since >= 0, w.lost_step >= 0, w.large_step >= 0
    sat = w.n_sat > lim.share * n_counted
    neg = jnp.int32(-1)
    return Diagnosis(lc, cl, sat, le, w.cycle_since, w.lost_step, jnp.where(sat, w.sat_step, neg), w.large_step, share)


def classify(d: Diagnosis) -> tuple[Array, Array]:
    """``(code, step)`` of a run that did not diverge, by the precedence of the module docstring."""
    code, step = jnp.int32(OK), jnp.int32(-1)
    for hit, c, s in ((d.large_error, LARGE_ERROR, d.large_error_step), (d.saturated, SATURATED, d.saturated_step),
                      (d.limit_cycle, LIMIT_CYCLE, d.limit_cycle_step), (d.contact_lost, CONTACT_LOST, d.contact_lost_step)):
        code, step = jnp.where(hit, c, code), jnp.where(hit, s, step)  # later entries take precedence
    return code.astype(jnp.int32), step.astype(jnp.int32)
