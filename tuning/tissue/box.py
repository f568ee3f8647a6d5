"""The tissue box and its pass rate: one controller parameter set evaluated on a sample of the box.

The box is the spec's plausible tissue (``jaxforce.world.TISSUE_BOX``): stiffness ``lam`` in
[5e3, 1e5] N/m^nu (log-spaced), Hunt-Crossley damping ratio ``a_hc`` in [5, 100] s/m
(``gamma = 1.5 a_hc lam``), exponent ``nu`` in [1.2, 1.9]. The headline sample is the issue's
(issue 16): ``jaxforce sweep --lhs 2048 --range membrane.lam=5e3:1e5:log --range membrane.a_hc=5:100
--range membrane.nu=1.2:1.9 --duration 5 --freq 0.5``, with the spacing of ``TISSUE_BOX`` (``lam``
log, ``a_hc`` and ``nu`` uniform), from which the tuner's training membranes are drawn too. Every
evaluation is :func:`jaxforce.run_sweep`; nothing here simulates.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

import jaxforce
from jaxforce import ParameterError

PASS_THRESHOLD = 0.02  # N: MaxAE pass criterion (10 % of the 0.2 N reference peak)
AXIS_LABELS = {"membrane.lam": "λ [N/m^ν]", "membrane.a_hc": "a_hc [s/m]", "membrane.nu": "ν [-]"}


def tissue_box() -> dict[str, tuple[float, float, bool]]:
    """``{path: (lo, hi, log)}``: ``TISSUE_BOX`` as floats."""
    from jaxforce.world import TISSUE_BOX

    return {k: (float(lo), float(hi), bool(log)) for k, (lo, hi, log) in TISSUE_BOX.items()}


def check_ranges(ranges: dict[str, tuple[float, float, bool]]) -> None:
    """Every range inside the spec's box (raises :class:`jaxforce.ParameterError` naming the field)."""
    box = tissue_box()
    for k, (lo, hi, _) in ranges.items():
        if k not in box:
            raise ParameterError(f"tissue box: axis {k!r} is not a tissue axis; allowed: {sorted(box)}")
        blo, bhi, _ = box[k]
        for name, v in (("lo", lo), ("hi", hi)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not blo <= v <= bhi:
                raise ParameterError(f"tissue box: {k}.{name} = {v!r}; allowed: a number in [{blo:g}, {bhi:g}]")
        if not lo < hi:
            raise ParameterError(f"tissue box: {k} = {lo!r}:{hi!r} is empty or inverted; allowed: lo < hi")


def _check_int(name: str, v, lo: int, hi: int) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
        raise ParameterError(f"tissue box: {name} = {v!r}; allowed: an integer in [{lo}, {hi}]")


@dataclasses.dataclass(frozen=True)
class BoxSample:
    """A Latin-hypercube sample of the box and the run it is evaluated with.

    Attributes:
      n: points of the LHS.
      seed: sampler seed and noise seed of every point (keep it disjoint from the tuning sets').
      freq: reference frequency, Hz.
      duration: simulated time per run, s.
      world: world preset.
      ranges: ``{path: (lo, hi, log)}`` (default: the whole box, :func:`tissue_box`).
      offset: reference offset (preload) ``F_pre``, N (the paper's reference: 0). Lifts the
        reference's troughs off the tissue surface (docs/tissue-box.md, "Where the shipped sets
        fail"). In ``[0, PASS_THRESHOLD)``: a run starts at ``F = 0``, so its first error is ``F_pre``.
    """

    n: int = 2048
    seed: int = 2026
    freq: float = 0.5
    duration: float = 5.0
    world: str = "default"
    ranges: tuple = ()
    offset: float = 0.0

    def box(self) -> dict[str, tuple[float, float, bool]]:
        return dict(self.ranges) if self.ranges else tissue_box()

    def check(self) -> None:
        _check_int("n", self.n, 1, 10**7)
        _check_int("seed", self.seed, 0, 2**31 - 1)
        for name, v, lo, hi in (("freq", self.freq, 0.0, 100.0), ("duration", self.duration, 0.0, 600.0)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo < v <= hi:
                raise ParameterError(f"tissue box: {name} = {v!r}; allowed: a number in ({lo:g}, {hi:g}]")
        v = self.offset
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v < PASS_THRESHOLD:
            raise ParameterError(f"tissue box: offset = {v!r} N; allowed: a preload in [0, {PASS_THRESHOLD:g}) N "
                                 "(a run starts at F = 0, so its first error is the preload)")
        if self.world not in jaxforce.WORLD_PRESETS:
            raise ParameterError(f"tissue box: world = {self.world!r}; allowed: {sorted(jaxforce.WORLD_PRESETS)}")
        check_ranges(self.box())

    def command(self, controllers: Sequence[str], params_files: dict[str, str]) -> str:
        """The equivalent ``jaxforce sweep`` command line."""
        rng = " ".join(f"--range {k}={lo:g}:{hi:g}{':log' if log else ''}" for k, (lo, hi, log) in self.box().items())
        ctl = " ".join(f"--controller {c}" for c in controllers)
        prm = " ".join(f"--params {c}={f}" for c, f in params_files.items())
        off = f"--offset {self.offset:g} " if self.offset else ""
        return (f"jaxforce sweep --lhs {self.n} {rng} --duration {self.duration:g} --freq {self.freq:g} {off}"
                f"--world {self.world} --seed {self.seed} {ctl} {prm}").strip()


def sweep_config(sample: BoxSample, controllers: Sequence[str], params_files: dict[str, str] | None = None,
                 **extra) -> jaxforce.SweepConfig:
    """The :class:`jaxforce.SweepConfig` of ``sample`` for ``controllers`` (checked first)."""
    sample.check()
    ranges = tuple(jaxforce.Range(k, lo, hi, log) for k, (lo, hi, log) in sample.box().items())
    return jaxforce.SweepConfig(controllers=tuple(controllers), params_files=tuple((params_files or {}).items()),
                                world=sample.world, freq=float(sample.freq), duration=float(sample.duration),
                                offset=float(sample.offset),
                                sampler="lhs", n_samples=int(sample.n), ranges=ranges, seed=int(sample.seed),
                                threshold=PASS_THRESHOLD, heatmap=("membrane.lam", "membrane.a_hc"), **extra)


def status_counts(table: dict[str, np.ndarray], controller: str) -> dict[str, int]:
    """Runs of ``controller`` per status class, by the simulator's names (``jaxforce.simulate.STATUS_NAMES``)."""
    from jaxforce.sweep.status import counts

    return counts(np.asarray(table["status_code"])[np.asarray(table["controller"]) == controller])


def pass_mask(table: dict[str, np.ndarray], controller: str) -> np.ndarray:
    """Per point of ``controller``: the sweep's pass test (:func:`jaxforce.sweep.table.passed`: ok, gains not
    failing Property 1, MaxAE <= :data:`PASS_THRESHOLD`)."""
    from jaxforce.sweep.table import passed, rows_of

    return passed(rows_of(table, controller), "maxae", PASS_THRESHOLD)


A_HC_EDGES = (5, 20, 40, 60, 80, 100)
"""Bands of the damping ratio ``a_hc``, s/m, that box summaries report by."""
BAND_EDGES = {"a_hc": A_HC_EDGES, "lam": (5e3, 1e4, 2e4, 4e4, 1e5), "nu": (1.2, 1.4, 1.6, 1.8, 1.9)}
"""Bands of each tissue column (``lam`` N/m^nu, ``a_hc`` s/m, ``nu``), spanning ``TISSUE_BOX``."""


def band_rates(x, flags, edges: Sequence[float], key: str, rate: str) -> list:
    """The share of ``flags`` (booleans) that are true in each band ``[edges[i], edges[i+1])`` of the
    values ``x`` (the last band closed): ``[{key: [lo, hi], "n": count, rate: share}, ...]``, the share
    NaN for an empty band."""
    x, flags = np.asarray(x, dtype=float), np.asarray(flags, dtype=bool)
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (x >= lo) & ((x < hi) if hi != edges[-1] else (x <= hi))
        rows.append({key: [float(lo), float(hi)], "n": int(m.sum()),
                     rate: float(flags[m].mean()) if m.any() else math.nan})
    return rows


def by_band(table: dict[str, np.ndarray], controller: str, edges: Sequence[float] = A_HC_EDGES) -> list:
    """Pass rate per ``a_hc`` band ``[edges[i], edges[i+1])`` (s/m): where in the box a set fails."""
    sel = np.asarray(table["controller"]) == controller
    return band_rates(np.asarray(table["membrane.a_hc"], dtype=float)[sel], pass_mask(table, controller),
                      edges, "a_hc", "pass_rate")


PHASES = ("after a trough", "before a peak", "after a peak", "before a trough")
"""Quarters of the sinusoid's period ``[0, 1/4), [1/4, 1/2), [1/2, 3/4), [3/4, 1)`` from a trough
(``F_d = F_pre`` at ``t = 0, 1/f, ...``; the peak at half the period): where a failing run's MaxAE falls."""


def by_phase(table: dict[str, np.ndarray], controller: str, freq: float) -> dict[str, int]:
    """Failing runs of ``controller`` (not :func:`pass_mask`) per quarter of the reference's period in
    which their MaxAE happened (the sweep's ``maxae_t``, s; :data:`PHASES`)."""
    sel = np.asarray(table["controller"]) == controller
    t = np.asarray(table["maxae_t"], dtype=float)[sel][~pass_mask(table, controller)]
    quarter = np.floor(4.0 * np.mod(freq * t, 1.0)).astype(int).clip(0, 3)
    return {name: int(np.sum(quarter == i)) for i, name in enumerate(PHASES)}


def evaluate(sample: BoxSample, params_files: dict[str, str], controllers: Sequence[str] | None = None, *,
             out_dir=None, progress: bool = False) -> dict:
    """Pass rate, status classes and MaxAE quantiles of each controller on ``sample``.

    Args:
      sample: the box sample and run settings.
      params_files: ``{controller: parameter file}``; a controller of ``controllers`` without one runs
        its shipped defaults.
      controllers: default: those of ``params_files``.
      out_dir: the sweep's output folder (chunks, points table, heatmap); ``None``: memory only.

    Returns:
      ``{"command", "n_points", "throughput_sims_per_s", "controllers": {name: {...}}, "table"}``; per
      controller its pass rate, status classes, MaxAE quantiles, pass rate per ``a_hc`` band
      (:func:`by_band`) and failing runs per quarter of the period (:func:`by_phase`).
    """
    ctrls = list(controllers or params_files)
    cfg = sweep_config(sample, ctrls, params_files)
    res = jaxforce.run_sweep(cfg, out_dir, progress=progress)
    out = {}
    for c in ctrls:
        sel = np.asarray(res.table["controller"]) == c
        m = np.asarray(res.table["maxae"], dtype=float)[sel]
        passed = pass_mask(res.table, c)
        out[c] = {"params": params_files.get(c, "defaults"), "pass_rate": float(passed.mean()),
                  "n_pass": int(passed.sum()), "n_points": int(sel.sum()),
                  "status": status_counts(res.table, c),
                  "maxae_mN_quantiles_of_ok": {q: float(np.nanpercentile(m, p) * 1e3) if np.isfinite(m).any() else math.nan
                                               for q, p in (("p50", 50), ("p90", 90), ("max", 100))},
                  "by_a_hc": by_band(res.table, c), "failures_by_phase": by_phase(res.table, c, sample.freq)}
    return {"command": sample.command(ctrls, params_files), "n_points": sample.n,
            "throughput_sims_per_s": res.throughput, "controllers": out, "table": res.table,
            "sweep_config": cfg.as_dict()}
