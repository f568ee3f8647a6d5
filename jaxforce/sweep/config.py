"""What defines a sweep: :class:`SweepConfig`, its TOML form, and its checks.

Every field is checked when the config is built (type and range, one line
naming the field, the value and the allowed range); what needs the
controllers, the world or JAX is checked by :func:`jaxforce.sweep.plan`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any, Iterable

from ..analysis.status import StatusThresholds, thresholds_from
from ..plotting import check_dpi
from ..validation import ParameterError, check_choice, check_distinct, check_int, check_list, check_range
from .design import Axis, Range, check_user_linspace, count, number
from .targets import canonical

METRIC_FIELDS = (
    "rmse", "mae", "maxae", "maxae_pct", "maxae_t", "effort_nn", "effort_s", "nn_share",
    "tv_u", "max_F", "thm1_fraction", "v_decrease_fraction", "e_trend",
)
PASS_METRICS = ("rmse", "mae", "maxae", "maxae_pct", "effort_nn", "effort_s", "tv_u", "max_F")
"""Metrics a pass criterion ``metric <= threshold`` can use: those where lower is better (not the
fractions ``thm1_fraction`` and ``v_decrease_fraction``, where higher is better, nor the shares and
trends, which have no better side, nor ``maxae_t``, a time); every metric of :data:`METRIC_FIELDS` can be plotted."""
PLOT_FORMATS = ("png", "pdf", "svg")

# (field, lo, hi, lo_open) of the numeric fields; None: no check beyond "a finite number".
_NUMBERS = (
    ("freq", 0.0, 1e4, False), ("peak", 0.0, 1e3, False), ("offset", -1e3, 1e3, False),
    ("duration", 0.0, 1e5, True), ("x0", -1.0, 1.0, False), ("force_limit", 0.0, math.inf, True),
    ("effort_window", 0.0, math.inf, False), ("threshold", 0.0, math.inf, True), ("cvar_alpha", 0.0, 1.0, False),
)


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Everything that defines a sweep (plain data; build from TOML with :func:`load_config`).

    Attributes:
      controllers: controller names, each evaluated over the whole design.
      params_files: ``((controller, parameter file), ...)`` replacing the default parameters.
      world: world preset.
      membrane: membrane preset, or a JSON/TOML file with ``lam``, ``gamma``, ``nu``
        (as ``jaxforce simulate --membrane``).
      freq: reference frequency, Hz; peak: reference peak, N; offset: preload ``F_pre``, N.
      duration: simulated time per run, s.
      x0: initial position, m.
      grid: grid axes (the design is their Cartesian product ...).
      sampler: ``"none"``, ``"random"`` or ``"lhs"``; n_samples: samples
        (... times these samples over ``ranges``).
      ranges: sampled axes.
      seed: noise seed of every point (unless ``seed`` is a grid axis) and sampler seed.
      chunk_size: points per chunk (rounded up to a multiple of the device count).
      dtype: ``"float64"`` (needs ``jax_enable_x64``) or ``"float32"``.
      memory_limit: bytes a chunk may use (``None``: half the free host memory on CPU,
        80 % of an accelerator's free memory).
      too_large: ``"shrink"`` the chunk to fit memory (saying so) or ``"refuse"``.
      force_limit, effort_window: :class:`jaxforce.SimOptions` fields.
      status: the status detectors' thresholds (:class:`jaxforce.StatusThresholds`; TOML ``[status]``,
        CLI ``--status KEY=VALUE``; docs/statuses.md). They decide each run's status, hence its pass.
      metric, threshold: pass criterion ``metric <= threshold`` (default MaxAE <= 0.02 N, 10 % of 0.2 N).
      cvar_alpha: CVaR level (mean of the worst ``1 - alpha`` fraction).
      heatmap: two parameter paths for the heatmaps (``None``: the first two axes).
      heatmap_metric: metric shown in the plots (``None``: ``metric``).
      formats: plot file formats, any of ``png``, ``pdf``, ``svg``.
      dpi: resolution of raster plots.
    """

    controllers: tuple[str, ...] = ("proposed",)
    params_files: tuple[tuple[str, str], ...] = ()
    world: str = "default"
    membrane: str = "single_layer"
    freq: float = 0.5
    peak: float = 0.2
    offset: float = 0.0
    duration: float = 5.0
    x0: float = 0.0
    grid: tuple[Axis, ...] = ()
    sampler: str = "none"
    n_samples: int = 0
    ranges: tuple[Range, ...] = ()
    seed: int = 0
    chunk_size: int = 1024
    dtype: str = "float64"
    memory_limit: float | None = None
    too_large: str = "shrink"
    force_limit: float = 50.0
    effort_window: float = 5.0
    status: StatusThresholds = StatusThresholds()
    metric: str = "maxae"
    threshold: float = 0.02
    cvar_alpha: float = 0.9
    heatmap: tuple[str, str] | None = None
    heatmap_metric: str | None = None
    formats: tuple[str, ...] = ("png",)
    dpi: int = 150

    def __post_init__(self):
        w = "SweepConfig"
        for name in ("controllers", "formats", "heatmap", "grid", "ranges", "params_files"):
            if getattr(self, name) is not None:  # heatmap may be None
                check_list(w, name, getattr(self, name))
        for name in ("world", "membrane"):  # a table or a number used to be a TypeError deep in the loader
            v = getattr(self, name)
            if not isinstance(v, str) or not v.strip():
                allowed = "a world preset name" if name == "world" else "a membrane preset name or a JSON/TOML file"
                raise ParameterError(f"{w}.{name} = {v!r}; allowed: {allowed} (a non-empty string)")
        for name, lo, hi, lo_open in _NUMBERS:
            v = number(f"{w}.{name}", getattr(self, name))
            check_range(w, name, v, lo, hi, lo_open=lo_open, hi_open=name == "cvar_alpha")
            object.__setattr__(self, name, v)
        if not isinstance(self.status, StatusThresholds):
            object.__setattr__(self, "status", thresholds_from(self.status, f"{w}.status"))
        if self.memory_limit is not None:
            check_range(w, "memory_limit", number(f"{w}.memory_limit", self.memory_limit), 0.0, lo_open=True)
        check_int(w, "chunk_size", self.chunk_size, 1, 10**7)
        check_int(w, "seed", self.seed, 0, 2**31 - 1)
        check_dpi(self.dpi, w)
        check_choice(w, "dtype", self.dtype, ("float32", "float64"))
        check_choice(w, "too_large", self.too_large, ("shrink", "refuse"))
        check_choice(w, "metric", self.metric, PASS_METRICS)  # the pass test is metric <= threshold
        if self.heatmap_metric is not None:
            check_choice(w, "heatmap_metric", self.heatmap_metric, METRIC_FIELDS)
        for f in self.formats:
            check_choice(w, "formats", f, PLOT_FORMATS)
        if not self.formats:
            raise ParameterError(f"{w}.formats is empty; allowed: any of {list(PLOT_FORMATS)}")
        if not self.controllers or not all(isinstance(c, str) and c for c in self.controllers):
            raise ParameterError(f"{w}.controllers = {list(self.controllers)!r}: give at least one controller name")
        if self.heatmap is not None:
            if len(self.heatmap) != 2:
                raise ParameterError(f"{w}.heatmap = {list(self.heatmap)}: give two axes X,Y")
            object.__setattr__(self, "heatmap", tuple(canonical(h) for h in self.heatmap))
            if self.heatmap[0] == self.heatmap[1]:
                raise ParameterError(f"{w}.heatmap = {list(self.heatmap)}: the same axis twice; allowed: two "
                                     "different axes X,Y")
        for name in ("grid", "ranges", "controllers", "params_files", "formats"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        given: dict[str, str] = {}
        for name, path in self.params_files:
            if name in given and given[name] != path:
                raise ParameterError(f"{w}.params_files: controller {name!r} has two parameter files, "
                                     f"{given[name]!r} and {path!r}; allowed: one per controller")
            given[name] = path

    def as_dict(self) -> dict:
        """Plain JSON-able view (for manifests)."""
        d = dataclasses.asdict(self)
        d["grid"] = [{"name": a.name, "values": list(a.values), "log": a.log} for a in self.grid]
        d["ranges"] = [dataclasses.asdict(r) for r in self.ranges]
        d["params_files"] = dict(self.params_files)
        return d


def load_config(path: str | os.PathLike, **overrides: Any) -> SweepConfig:
    """Read a TOML (or JSON) sweep configuration; ``overrides`` (the CLI's flags) replace its top-level fields.

    Layout (every key optional; docs/sweeps.md)::

        controllers = ["proposed", "wo_smc"]
        duration = 5.0
        [params]                     # controller -> parameter file
        proposed = "tuned.json"
        [grid]                       # [lo, hi, n], {lo, hi, n, log}, or {values = [...]}
        "membrane.nu" = [1.2, 1.9, 8]
        [sample]                     # random or Latin-hypercube samples
        method = "lhs"
        n = 256
        [sample.ranges]              # [lo, hi] or {lo, hi, log}
        "params.b_hat" = {lo = 0.1, hi = 0.4}
        [status]                     # status thresholds (jaxforce.StatusThresholds fields)
        cycle_band = 0.1

    ``overrides["status"]``, a ``{field: value}`` mapping (``--status KEY=VALUE``), replaces single
    fields of the file's ``[status]``.
    """
    from ..io import read_mapping

    p = Path(path)
    return config_from_dict(read_mapping(p, "sweep config"), where=p.name, **overrides)


def _axis(where: str, name: str, spec: Any) -> Axis:
    w = f"{where}: grid.{name}"
    if isinstance(spec, list) and len(spec) == 3:
        lo, hi, n = number(f"{w}[0]", spec[0]), number(f"{w}[1]", spec[1]), count(f"{w}[2]", spec[2])
        check_user_linspace(w, lo, hi, n)
        return Axis.linspace(name, lo, hi, n)
    if isinstance(spec, dict) and set(spec) <= {"values", "log"} and "values" in spec:
        if not isinstance(spec["values"], list):
            raise ParameterError(f"{w}.values = {spec['values']!r} must be a list of numbers")
        return Axis(name, tuple(number(f"{w}.values", v) for v in spec["values"]), _flag(f"{w}.log", spec.get("log", False)))
    if isinstance(spec, dict) and set(spec) <= {"lo", "hi", "n", "log"} and {"lo", "hi", "n"} <= set(spec):
        lo, hi, n = number(f"{w}.lo", spec["lo"]), number(f"{w}.hi", spec["hi"]), count(f"{w}.n", spec["n"])
        check_user_linspace(w, lo, hi, n)
        return Axis.linspace(name, lo, hi, n, _flag(f"{w}.log", spec.get("log", False)))
    raise ParameterError(f"{w} = {spec!r} must be [lo, hi, n], {{lo, hi, n, log}} or {{values = [...]}}")


def _range(where: str, name: str, spec: Any) -> Range:
    w = f"{where}: sample.ranges.{name}"
    if isinstance(spec, list) and len(spec) == 2:
        return Range(name, number(f"{w}[0]", spec[0]), number(f"{w}[1]", spec[1]))
    if isinstance(spec, dict) and set(spec) <= {"lo", "hi", "log"} and {"lo", "hi"} <= set(spec):
        return Range(name, number(f"{w}.lo", spec["lo"]), number(f"{w}.hi", spec["hi"]), _flag(f"{w}.log", spec.get("log", False)))
    raise ParameterError(f"{where}: sample.ranges.{name} = {spec!r} must be [lo, hi] or {{lo, hi, log}}")


def config_from_dict(data: dict, where: str = "config", **overrides: Any) -> SweepConfig:
    """Build a :class:`SweepConfig` from the nested mapping of :func:`load_config`."""
    data = dict(data)
    kw: dict[str, Any] = {}
    if isinstance(data.get("controllers"), list):  # a name twice would be swept twice
        check_distinct(f"{where}: controllers", data["controllers"])
    if "grid" in data:
        grid = data.pop("grid")
        if not isinstance(grid, dict):
            raise ParameterError(f"{where}: grid = {grid!r} must be a table [grid] of axes, e.g. "
                                 "\"membrane.nu\" = [1.2, 1.9, 8]")
        if not grid:
            raise ParameterError(f"{where}: [grid] is empty; give at least one axis, e.g. \"membrane.nu\" = [1.2, 1.9, 8]")
        kw["grid"] = tuple(_axis(where, name, spec) for name, spec in grid.items())
    sample = data.pop("sample", None)
    if sample is not None:
        if not isinstance(sample, dict):
            raise ParameterError(f"{where}: [sample] must be a table with method, n and [sample.ranges]")
        sample = dict(sample)
        kw["sampler"] = sample.pop("method", "random")
        if "n" in sample:  # a TOML value, named as such (the CLI's --lhs / --random N replace it)
            kw["n_samples"] = count(f"{where}: sample.n", sample.pop("n"))
        elif overrides.get("n_samples") is None:
            raise ParameterError(f"{where}: [sample] has no n; give the number of points, e.g. n = 1024")
        ranges = sample.pop("ranges", {})
        if not isinstance(ranges, dict):
            raise ParameterError(f"{where}: sample.ranges = {ranges!r} must be a table [sample.ranges] of ranges, "
                                 "e.g. \"membrane.nu\" = [1.2, 1.9]")
        if not ranges:
            raise ParameterError(f"{where}: [sample.ranges] is empty; give at least one range, e.g. "
                                 "\"membrane.nu\" = [1.2, 1.9]")
        kw["ranges"] = tuple(_range(where, name, spec) for name, spec in ranges.items())
        if sample:
            raise ParameterError(f"{where}: unknown key(s) in [sample]: {sorted(sample)}; allowed: method, n, ranges")
    overrides = dict(overrides)
    table, flags = data.pop("status", None), overrides.pop("status", None)  # flags replace single fields
    if table is not None and not isinstance(table, dict):
        raise ParameterError(f"{where}: [status] = {table!r} must be a table of status thresholds, "
                             "e.g. cycle_band = 0.1 (docs/statuses.md)")
    if table is not None or flags:
        # name where the values came from: the flags, the config's table, or both
        src = {(False, True): "--status", (True, False): f"{where}: [status]"}.get(
            (bool(table), bool(flags)), f"{where}: [status] with --status")
        kw["status"] = thresholds_from({**(table or {}), **(flags or {})}, src)
    params = data.pop("params", None)
    if params is not None and not isinstance(params, dict):
        raise ParameterError(f"{where}: [params] = {params!r} must be a table of controller = \"parameter file\"")
    for k, v in (params or {}).items():
        if not isinstance(v, str) or not v:
            raise ParameterError(f"{where}: params.{k} = {v!r} must be the path of a parameter file (a string)")
    if params:
        kw["params_files"] = tuple((str(k), str(v)) for k, v in params.items())
    inner = {"grid", "ranges", "params_files", "sampler", "n_samples", "status"}
    fields = {f.name for f in dataclasses.fields(SweepConfig)} - inner
    for k, v in data.items():
        if k not in fields:
            raise ParameterError(f"{where}: unknown key {k!r}; allowed: {sorted(fields)} and [grid], [sample], [params], [status]")
        kw[k] = tuple(v) if isinstance(v, list) else v
    kw.update({k: v for k, v in overrides.items() if v is not None})
    return SweepConfig(**kw)


def _flag(field: str, value) -> bool:
    """A TOML boolean (``true`` / ``false``); anything else (``"no"``, ``1``) is refused, not read as truthy."""
    if not isinstance(value, bool):
        raise ParameterError(f"{field} = {value!r}; allowed: true or false")
    return value


def params_files_from_paths(specs: Iterable[str | os.PathLike]) -> tuple[tuple[str, str], ...]:
    """``((controller, path), ...)`` for ``[NAME=]FILE`` parameter arguments, each keyed by the controller
    its file names (``NAME=``, as in ``jaxforce experiment``, insists on that controller)."""
    from ..io import load_params_spec

    out = []
    for spec in specs:
        name, _, path = load_params_spec(spec)
        out.append((name, path))
    return tuple(out)
