"""The design of a sweep: grid axes, sampled ranges, and the table of points they make.

A grid axis (:class:`Axis`) is a parameter path and its values; the design is
the Cartesian product of the grid axes, times ``n`` random or Latin-hypercube
samples over the sampled ranges (:class:`Range`). ``seed`` as a grid axis
gives each point its own noise seed; otherwise every point uses the config's
seed (common random numbers). Names are resolved to their canonical path once,
when an axis is built (:func:`jaxforce.sweep.targets.canonical`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from ..validation import ParameterError, repeated
from .targets import canonical

MAX_POINTS = 10**8


def number(where: str, value: Any, text: bool = False) -> float:
    """``value`` as a finite float, or ParameterError naming ``where`` and the value.

    ``text``: ``value`` may be a string to parse (a CLI argument); otherwise a
    string (e.g. ``"0.5"`` in a TOML file) is refused like any other non-number.
    """
    kinds = (int, float, np.integer, np.floating) + ((str,) if text else ())
    if isinstance(value, bool) or not isinstance(value, kinds):
        raise ParameterError(f"{where} = {value!r} is not a number")
    try:
        x = float(value)
    except ValueError:
        raise ParameterError(f"{where} = {value!r} is not a number") from None
    if not math.isfinite(x):
        raise ParameterError(f"{where} = {value!r} is not finite")
    return x


def count(where: str, value: Any, text: bool = False) -> int:
    """``value`` as a number of points, an integer in ``[1, MAX_POINTS]`` (``8.0`` accepted); a string
    only where ``text`` says it is a CLI argument (a TOML ``"2"`` is refused, as :func:`number` does)."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, str) and text:  # a CLI argument
        x = number(where, value, text=True)
        value = int(x) if x.is_integer() else value
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or not 1 <= value <= MAX_POINTS:
        shown = f"{float(value):g}" if isinstance(value, (int, np.integer)) and abs(value) > 1e15 else repr(value)
        raise ParameterError(f"{where} = {shown}: the number of points must be an integer in the allowed "
                             f"range [1, {MAX_POINTS:.0e}]")
    return int(value)


def _check_bounds(where: str, lo: float, hi: float, log: bool, n: int) -> None:
    if lo > hi:
        raise ParameterError(f"{where}: inverted range {lo:g}:{hi:g} (low must not exceed high)")
    if n > 1 and lo == hi:
        raise ParameterError(f"{where}: empty range {lo:g}:{hi:g} with {n} points")

    if log and lo <= 0:
        raise ParameterError(f"{where}: a log axis needs positive bounds; got {lo:g}:{hi:g}")


def check_user_linspace(where: str, lo: Any, hi: Any, n: Any) -> None:
    """A user's ``LO:HI:N`` (CLI or TOML): one point between two different bounds would silently drop
    ``HI``, so it is refused (an internal one-point axis, e.g. a map's 1 x N grid, takes ``LO``)."""
    if n == 1 and lo != hi:
        raise ParameterError(f"{where}: one point from {lo:g} to {hi:g} would drop {hi:g}; allowed: N >= 2, "
                             f"or the single value ({lo:g} or {lo:g}:{lo:g}:1)")


@dataclasses.dataclass(frozen=True)
class Axis:
    """A grid axis: a parameter path and the values it takes (``log``: geometric spacing, for plots)."""

    name: str
    values: tuple[float, ...]
    log: bool = False

    def __post_init__(self):
        object.__setattr__(self, "name", canonical(self.name))
        where = f"grid axis {self.name!r}"
        vals = tuple(number(f"{where} value", v) for v in self.values)
        if not vals:
            raise ParameterError(f"{where}: no values (an empty grid axis); give LO:HI:N or V1,V2,...")
        if self.log and min(vals) <= 0:
            raise ParameterError(f"{where}: a log axis needs positive values; got {min(vals):g}")
        object.__setattr__(self, "values", vals)

    @classmethod
    def linspace(cls, name: str, lo: Any, hi: Any, n: Any, log: bool = False) -> "Axis":
        """``n`` values from ``lo`` to ``hi``, evenly (or, with ``log``, geometrically) spaced."""
        where = f"grid axis {name!r}"
        lo, hi = number(f"{where} lo", lo), number(f"{where} hi", hi)
        n = count(f"{where} n", n)
        _check_bounds(where, lo, hi, log, n)
        vals = np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)
        return cls(name, tuple(float(v) for v in vals), log)


@dataclasses.dataclass(frozen=True)
class Range:
    """A sampled axis for random / Latin-hypercube designs: ``[lo, hi]``, uniform or log-uniform."""

    name: str
    lo: float
    hi: float
    log: bool = False

    def __post_init__(self):
        object.__setattr__(self, "name", canonical(self.name))
        where = f"sample range {self.name!r}"
        lo, hi = number(f"{where} lo", self.lo), number(f"{where} hi", self.hi)
        _check_bounds(where, lo, hi, self.log, 2)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def scale(self, u: np.ndarray) -> np.ndarray:
        """Map ``u`` in ``[0, 1)`` onto the range."""
        if self.log:
            return self.lo * np.exp(u * math.log(self.hi / self.lo))
        return self.lo + u * (self.hi - self.lo)


def _split(text: str, flag: str, form: str) -> tuple[str, list[str], bool]:
    if "=" not in text:
        raise ParameterError(f"{flag} {text!r}: expected {form}")
    name, spec = (s.strip() for s in text.split("=", 1))
    if not name or not spec:
        raise ParameterError(f"{flag} {text!r}: expected {form} (nothing after '=' is an empty axis)")
    parts = [s.strip() for s in spec.split(":")]
    log = parts[-1].lower() == "log"
    return name, parts[:-1] if log else parts, log


def parse_axis(text: str) -> Axis:
    """A CLI grid spec: ``PATH=LO:HI:N[:log]`` or ``PATH=V1,V2,...``."""
    form = "PATH=LO:HI:N[:log] or PATH=V1,V2,..."
    name, parts, log = _split(text, "--grid", form)
    if len(parts) == 1:
        vals = [v.strip() for v in parts[0].split(",")]
        if "" in vals and any(vals):  # a typo such as 1.2,,1.9 (no value at all: the empty-axis error below)
            raise ParameterError(f"--grid {text!r}: an empty value in the list; expected {form}")
        vals = [v for v in vals if v]
        return Axis(name, tuple(number(f"--grid {name} value", v, text=True) for v in vals), log)
    if len(parts) != 3:
        raise ParameterError(f"--grid {text!r}: expected {form}")
    where = f"--grid {name}"
    lo, hi = number(f"{where} LO", parts[0], True), number(f"{where} HI", parts[1], True)
    n = count(f"{where} N", parts[2], text=True)
    check_user_linspace(f"grid axis {name!r}", lo, hi, n)
    return Axis.linspace(name, lo, hi, n, log)


def parse_range(text: str) -> Range:
    """A CLI sample range: ``PATH=LO:HI[:log]``."""
    name, parts, log = _split(text, "--range", "PATH=LO:HI[:log]")
    if len(parts) != 2:
        raise ParameterError(f"--range {text!r}: expected PATH=LO:HI[:log]")
    where = f"--range {name}"
    return Range(name, number(f"{where} lo", parts[0], True), number(f"{where} hi", parts[1], True), log)


class Design(NamedTuple):
    """The points of a sweep.

    Attributes:
      names: canonical parameter paths, one per column (``seed`` excluded).
      values: ``(N, D)`` float64 parameter values.
      seeds: ``(N,)`` int64 noise seeds.
      log: per column, whether the axis is log-spaced (for plots).
    """

    names: tuple[str, ...]
    values: np.ndarray
    seeds: np.ndarray
    log: tuple[bool, ...]

    @property
    def n(self) -> int:
        return int(self.values.shape[0])


def lhs(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """Latin-hypercube sample of ``n`` points in ``[0, 1)^d`` (one point per stratum and dimension)."""
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def build_design(config: Any, check_size=None) -> Design:
    """The design of a :class:`jaxforce.SweepConfig`: grid product times samples, seeds split off.
    ``check_size(n)``, if given, is called with the number of points before the table is built (a
    memory check refuses a 1e8-point design at once instead of after building it).

    Raises:
      ParameterError: no axis at all, an axis twice, a sampler without ranges
        or ranges without a sampler, ``seed`` as a sampled range, non-integer
        seeds, more than :data:`MAX_POINTS` points.
    """
    grid, sampler, n_samples, ranges, seed = config.grid, config.sampler, config.n_samples, config.ranges, config.seed
    if sampler not in ("none", "random", "lhs"):
        raise ParameterError(f"sweep: sampler = {sampler!r} is unknown; allowed: ['lhs', 'none', 'random']")
    if sampler != "none":
        n_samples = count(f"sweep: --{sampler}", n_samples)
        if not ranges:
            raise ParameterError(f"sweep: --{sampler} {n_samples} needs at least one --range PATH=LO:HI")
    elif ranges:
        raise ParameterError("sweep: ranges were given but no sampler; add --random N or --lhs N")
    if not grid and not ranges:
        raise ParameterError("sweep: the design is empty (no --grid axis and no --range); give at least one axis "
                             "(for a single run use `jaxforce simulate`)")
    names = [a.name for a in grid] + [r.name for r in ranges]
    dup = sorted(repeated(names))
    if dup:
        raise ParameterError(f"sweep: parameter {dup[0]!r} appears twice")
    if any(r.name == "seed" for r in ranges):
        raise ParameterError("sweep: 'seed' can only be a grid axis (e.g. --grid seed=0:9:10)")
    n_grid = math.prod(len(a.values) for a in grid)
    n_samp = n_samples if sampler != "none" else 1
    if n_grid * n_samp > MAX_POINTS:
        raise ParameterError(f"sweep: {n_grid * n_samp} points is more than {MAX_POINTS}; split the sweep")
    if check_size is not None:
        check_size(n_grid * n_samp)
    if grid:
        mesh = np.meshgrid(*[np.asarray(a.values) for a in grid], indexing="ij")
        values = np.stack([m.ravel() for m in mesh], axis=1)
    else:
        values = np.zeros((1, 0))
    if sampler != "none":
        rng = np.random.default_rng(seed)
        u = lhs(n_samples, len(ranges), rng) if sampler == "lhs" else rng.random((n_samples, len(ranges)))
        samples = np.stack([r.scale(u[:, j]) for j, r in enumerate(ranges)], axis=1)
        values = np.concatenate([np.repeat(values, len(samples), axis=0), np.tile(samples, (len(values), 1))], axis=1)
    logs = [a.log for a in grid] + [r.log for r in ranges]
    if "seed" in names:
        j = names.index("seed")
        seeds = values[:, j]
        if np.any(seeds != np.round(seeds)) or np.any(seeds < 0) or np.any(seeds >= 2**31):
            raise ParameterError(f"sweep: seed values must be integers in [0, 2^31); got {[float(v) for v in sorted(set(seeds))[:5]]}")
        seeds = seeds.astype(np.int64)
        values = np.delete(values, j, axis=1)
        names.pop(j)
        logs.pop(j)
    else:
        seeds = np.full(len(values), seed, dtype=np.int64)
    return Design(tuple(names), np.ascontiguousarray(values, dtype=float), seeds, tuple(logs))
