"""Batch robustness sweeps: grids and random / Latin-hypercube samples over world and controller parameters.

A sweep evaluates one or several controllers at every point of a *design*
(a table of parameter values addressed by path, e.g. ``membrane.nu`` or
``params.b_hat``). The work is split into chunks of a fixed size, so memory
stays bounded whatever the sweep size; each chunk is one jitted call of
:func:`jaxforce.simulate` with ``SimOptions(record=False)`` (running sums only)
and :func:`jaxforce.from_accumulators`, vmapped, and split along the batch axis
over all ``jax.devices()`` with ``jax.shard_map`` over a 1-D mesh (the chunk is
padded to a multiple of the device count; on CPU each device runs its share
as ``lax.map`` over vmapped groups of :data:`CPU_MAP_BATCH` points). The same
code runs multi-host after ``jax.distributed.initialize()``: every process
builds the same design, feeds its addressable shards and gathers the results;
process 0 writes the files.

Every point carries the simulator's per-run status: ``ok``, or ``diverged``
with the step and the reason. Metrics of diverged points are NaN in the table
and summaries count and exclude them explicitly.

With an output folder every chunk is written atomically to
``chunks/<controller>-<start>-<stop>.npz`` together with a fingerprint of the
sweep; a rerun after an interruption reuses the chunks that match and only
computes the rest.

Parameter paths (see :func:`sweepable`):

* world leaves: ``plant.m``, ``plant.c``, ``plant.b``, ``plant.k``,
  ``plant.friction.F_c`` / ``F_s`` / ..., ``plant.drive.u_dz`` (``drive.u_dz``),
  ``plant.hysteresis.*``, ``membrane.lam`` (``membrane.lambda``),
  ``membrane.gamma``, ``membrane.nu``, ``sensors.force_noise``, ...;
* derived world axes: ``membrane.a_hc`` (sets ``gamma = 1.5 a_hc lambda``),
  ``membrane.thickness`` (multiplies ``lambda`` and ``gamma``; 2 is the
  two-layer preset), ``plant.friction.level`` (multiplies ``F_c`` and ``F_s``);
* controller leaves: ``params.<path>`` (alias ``ctrl.``), e.g. ``params.b_hat``
  (nominal ``b``: model mismatch), ``params.gains.mu``; ``params.b_nominal``
  is the nominal ``b`` of whichever controller runs (``b_hat`` of the
  learning controllers, ``b_n`` of PID+DOB), for side-by-side mismatch maps;
* reference leaves: ``reference.freq``, ``reference.offset``, ...;
* ``x0`` (initial position, m) and ``seed`` (noise seed, integer grid only).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
import warnings
from pathlib import Path
from typing import Any, Iterable, NamedTuple, Sequence

import numpy as np

from .._pytree import to_dict
from ..io import atomic_savez
from ..validation import ParameterError

METRIC_FIELDS = (
    "rmse", "mae", "maxae", "maxae_pct", "effort_nn", "effort_s", "nn_share",
    "tv_u", "max_F", "thm1_fraction", "v_decrease_fraction", "e_trend",
)
#: Metrics summarised (higher is worse except ``thm1_fraction``).
SUMMARY_METRICS = ("rmse", "mae", "maxae", "maxae_pct", "tv_u", "thm1_fraction")
DERIVED = ("membrane.a_hc", "membrane.thickness", "plant.friction.level")
_DERIVED_ORDER = {name: i for i, name in enumerate(DERIVED)}
_PREFIX_ALIASES = (
    ("world.", ""),
    ("ctrl.", "params."),
    ("controller.", "params."),
    ("ref.", "reference."),
    ("drive.", "plant.drive."),
    ("friction.", "plant.friction."),
    ("hysteresis.", "plant.hysteresis."),
)
_NAME_ALIASES = {"membrane.lambda": "membrane.lam", "freq": "reference.freq", "b_hat": "params.b_hat", "b_nominal": "params.b_nominal"}
#: Fields that hold a controller's nominal ``b`` (model mismatch), in the order they are looked for.
NOMINAL_B_FIELDS = ("b_hat", "b_n")
MAX_POINTS = 10**8
#: Above this many rows only ``points.npz`` is written (a CSV would be slow and huge).
CSV_MAX_ROWS = 1_000_000


class SweepWarning(UserWarning):
    """A sweep setting was adjusted (e.g. the chunk size shrunk to fit memory)."""


# --------------------------------------------------------------------------- design


@dataclasses.dataclass(frozen=True)
class Axis:
    """A grid axis: a parameter path and the values it takes.

    Build with :meth:`linspace` (``log=True``: geometric spacing) or give the
    values directly.
    """

    name: str
    values: tuple[float, ...]
    log: bool = False

    @classmethod
    def linspace(cls, name: str, lo: float, hi: float, n: int, log: bool = False) -> "Axis":
        where = f"grid axis {name!r}"
        _check_count(where, n)
        lo, hi = float(lo), float(hi)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ParameterError(f"{where}: bounds must be finite; got {lo:g}:{hi:g}")
        if lo > hi:
            raise ParameterError(f"{where}: inverted range {lo:g}:{hi:g} (low must not exceed high)")
        if n > 1 and lo == hi:
            raise ParameterError(f"{where}: empty range {lo:g}:{hi:g} with {n} points")
        if log and lo <= 0:
            raise ParameterError(f"{where}: a log axis needs positive bounds; got {lo:g}:{hi:g}")
        vals = np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)
        return cls(name, tuple(float(v) for v in vals), log)

    def __post_init__(self):
        if len(self.values) == 0:
            raise ParameterError(f"grid axis {self.name!r}: no values")
        if not all(math.isfinite(float(v)) for v in self.values):
            raise ParameterError(f"grid axis {self.name!r}: values must be finite; got {list(self.values)}")


@dataclasses.dataclass(frozen=True)
class Range:
    """A sampled axis for random / Latin-hypercube designs: ``[lo, hi]``, uniform or log-uniform."""

    name: str
    lo: float
    hi: float
    log: bool = False

    def __post_init__(self):
        where = f"sample range {self.name!r}"
        lo, hi = float(self.lo), float(self.hi)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ParameterError(f"{where}: bounds must be finite; got {lo:g}:{hi:g}")
        if lo > hi:
            raise ParameterError(f"{where}: inverted range {lo:g}:{hi:g} (low must be below high)")
        if lo == hi:
            raise ParameterError(f"{where}: empty range {lo:g}:{hi:g}")
        if self.log and lo <= 0:
            raise ParameterError(f"{where}: a log range needs positive bounds; got {lo:g}:{hi:g}")

    def scale(self, u: np.ndarray) -> np.ndarray:
        if self.log:
            return self.lo * np.exp(u * math.log(self.hi / self.lo))
        return self.lo + u * (self.hi - self.lo)


def _check_count(where: str, n: Any) -> None:
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ParameterError(f"{where}: the number of points must be an integer >= 1; got {n!r}")


def parse_axis(text: str) -> Axis:
    """Parse a CLI grid spec: ``PATH=LO:HI:N[:log]`` or ``PATH=V1,V2,...``."""
    name, spec = _split_spec(text, "--grid", "PATH=LO:HI:N[:log] or PATH=V1,V2,...")
    if ":" not in spec:
        return Axis(name, tuple(_num(text, v) for v in spec.split(",") if v.strip()))
    parts = spec.split(":")
    log = parts[-1].strip().lower() == "log"
    if log:
        parts = parts[:-1]
    if len(parts) != 3:
        raise ParameterError(f"--grid {text!r}: expected PATH=LO:HI:N[:log]")
    n = _num(text, parts[2])
    if n != int(n):
        raise ParameterError(f"--grid {text!r}: the number of points must be an integer; got {parts[2]!r}")
    return Axis.linspace(name, _num(text, parts[0]), _num(text, parts[1]), int(n), log)


def parse_range(text: str) -> Range:
    """Parse a CLI sample range: ``PATH=LO:HI[:log]``."""
    name, spec = _split_spec(text, "--range", "PATH=LO:HI[:log]")
    parts = spec.split(":")
    log = parts[-1].strip().lower() == "log"
    if log:
        parts = parts[:-1]
    if len(parts) != 2:
        raise ParameterError(f"--range {text!r}: expected PATH=LO:HI[:log]")
    return Range(name, _num(text, parts[0]), _num(text, parts[1]), log)


def _split_spec(text: str, flag: str, form: str) -> tuple[str, str]:
    if "=" not in text:
        raise ParameterError(f"{flag} {text!r}: expected {form}")
    name, spec = text.split("=", 1)
    if not name.strip() or not spec.strip():
        raise ParameterError(f"{flag} {text!r}: expected {form}")
    return name.strip(), spec.strip()


def _num(text: str, s: str) -> float:
    try:
        return float(s)
    except ValueError:
        raise ParameterError(f"{text!r}: {s!r} is not a number") from None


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


# --------------------------------------------------------------------------- configuration


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """Everything that defines a sweep (plain data; build from TOML with :func:`load_config`).

    Attributes:
      controllers: controller names, each evaluated over the whole design.
      params_files: ``{controller: parameter file}`` replacing the default parameters.
      world: world preset; membrane: membrane preset.
      freq: reference frequency, Hz; peak, offset: reference amplitude and preload, N.
      duration: simulated time per run, s.
      x0: initial position, m.
      grid: grid axes (the design is their Cartesian product ...).
      sampler: ``"none"``, ``"random"`` or ``"lhs"``; n_samples: samples
        (... times these samples over ``ranges``).
      ranges: sampled axes.
      seed: noise seed of every point (unless ``seed`` is a grid axis) and sampler seed.
      chunk_size: points per chunk (rounded up to a multiple of the device count).
      dtype: ``"float64"`` (needs ``jax_enable_x64``) or ``"float32"``.
      memory_limit: bytes a chunk may use (``None``: half the available memory).
      too_large: ``"shrink"`` the chunk to fit memory (saying so) or ``"refuse"``.
      force_limit, effort_window: :class:`jaxforce.SimOptions` fields.
      metric, threshold: pass criterion ``metric <= threshold`` (default MaxAE <= 10 % of 0.2 N).
      cvar_alpha: CVaR level (mean of the worst ``1 - alpha`` fraction).
      heatmap: two parameter paths for the heatmaps (``None``: the first two axes).
      heatmap_metric: metric shown in the heatmaps.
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
    metric: str = "maxae"
    threshold: float = 0.02
    cvar_alpha: float = 0.9
    heatmap: tuple[str, str] | None = None
    heatmap_metric: str | None = None

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["grid"] = [{"name": a.name, "values": list(a.values), "log": a.log} for a in self.grid]
        d["ranges"] = [dataclasses.asdict(r) for r in self.ranges]
        d["params_files"] = dict(self.params_files)
        return d


def load_config(path: str | os.PathLike, **overrides: Any) -> SweepConfig:
    """Read a TOML sweep configuration.

    Layout (every key optional)::

        controllers = ["proposed", "wo_smc"]
        world = "default"            # membrane, freq, duration, seed, chunk_size, dtype, ...
        metric = "maxae"
        threshold = 0.02
        heatmap = ["membrane.nu", "membrane.lam"]

        [params]                     # controller -> parameter file
        proposed = "tuned.json"

        [grid]                       # [lo, hi, n], {lo, hi, n, log}, or {values = [...]}
        "membrane.nu" = [1.2, 1.9, 8]
        "membrane.lam" = {lo = 5e3, hi = 1e5, n = 8, log = true}

        [sample]                     # random or Latin-hypercube samples
        method = "lhs"
        n = 256
        [sample.ranges]
        "params.b_hat" = {lo = 0.1, hi = 0.4}

    ``overrides`` replace top-level fields afterwards (the CLI's flags).
    """
    from ..io import read_mapping

    p = Path(path)
    return config_from_dict(read_mapping(p, "sweep config"), where=p.name, **overrides)


def config_from_dict(data: dict, where: str = "config", **overrides: Any) -> SweepConfig:
    """Build a :class:`SweepConfig` from the nested mapping of :func:`load_config`."""
    data = dict(data)
    kw: dict[str, Any] = {}
    grid = data.pop("grid", {}) or {}
    axes = []
    for name, spec in grid.items():
        if isinstance(spec, list) and len(spec) == 3:
            axes.append(Axis.linspace(name, spec[0], spec[1], _int_count(where, name, spec[2])))
        elif isinstance(spec, dict) and "values" in spec:
            axes.append(Axis(name, tuple(float(v) for v in spec["values"]), bool(spec.get("log", False))))
        elif isinstance(spec, dict) and {"lo", "hi", "n"} <= set(spec):
            axes.append(Axis.linspace(name, spec["lo"], spec["hi"], _int_count(where, name, spec["n"]), bool(spec.get("log", False))))
        else:
            raise ParameterError(f"{where}: grid.{name} must be [lo, hi, n], {{lo, hi, n, log}} or {{values = [...]}}")
    kw["grid"] = tuple(axes)
    sample = data.pop("sample", None)
    if sample:
        sample = dict(sample)
        kw["sampler"] = sample.pop("method", "random")
        kw["n_samples"] = sample.pop("n", 0)
        rs = []
        for name, spec in (sample.pop("ranges", {}) or {}).items():
            if isinstance(spec, list) and len(spec) == 2:
                rs.append(Range(name, spec[0], spec[1]))
            elif isinstance(spec, dict) and {"lo", "hi"} <= set(spec):
                rs.append(Range(name, spec["lo"], spec["hi"], bool(spec.get("log", False))))
            else:
                raise ParameterError(f"{where}: sample.ranges.{name} must be [lo, hi] or {{lo, hi, log}}")
        kw["ranges"] = tuple(rs)
        if sample:
            raise ParameterError(f"{where}: unknown key(s) in [sample]: {sorted(sample)}")
    params = data.pop("params", None)
    if params:
        kw["params_files"] = tuple((str(k), str(v)) for k, v in params.items())
    fields = {f.name for f in dataclasses.fields(SweepConfig)}
    for k, v in data.items():
        if k not in fields or k in ("grid", "ranges", "params_files", "sampler", "n_samples"):
            raise ParameterError(f"{where}: unknown key {k!r}; allowed: {sorted(fields - {'ranges', 'params_files', 'sampler', 'n_samples'})} and [grid], [sample], [params]")
        kw[k] = tuple(v) if isinstance(v, list) else v
    kw.update({k: v for k, v in overrides.items() if v is not None})
    return SweepConfig(**kw)


def _int_count(where: str, name: str, n: Any) -> int:
    if isinstance(n, float) and n == int(n):
        n = int(n)
    _check_count(f"{where}: grid.{name}", n)
    return int(n)


# --------------------------------------------------------------------------- parameter paths


class Target(NamedTuple):
    """Where a design column goes: ``kind`` in world/params/reference/derived/x0/seed, and the field path."""

    name: str
    kind: str
    path: tuple[str, ...]


def canonical(name: str) -> str:
    """The canonical spelling of a parameter path (aliases such as ``drive.u_dz`` resolved)."""
    n = name.strip()
    n = _NAME_ALIASES.get(n, n)
    for a, b in _PREFIX_ALIASES:
        if n.startswith(a):
            n = b + n[len(a):]
            break
    return _NAME_ALIASES.get(n, n)


def _leaf_paths(obj: Any, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(obj):
        if f.metadata.get("static"):
            continue
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out += _leaf_paths(v, f"{prefix}{f.name}.")
        elif np.ndim(v) == 0:
            out.append(prefix + f.name)
    return out


def sweepable(params: Any = None) -> list[str]:
    """The parameter paths a sweep accepts (world, derived, reference, ``params.*`` of ``params``)."""
    from ..reference import Reference
    from ..world.presets import World

    names = _leaf_paths(World()) + list(DERIVED) + ["reference." + p for p in _leaf_paths(Reference())]
    if params is not None:
        names += ["params." + p for p in _leaf_paths(params)]
    if params is not None and any(hasattr(params, f) for f in NOMINAL_B_FIELDS):
        names.append("params.b_nominal")
    return names + ["x0", "seed"]


def _walk(obj: Any, path: tuple[str, ...], where: str, name: str) -> Any:
    cur = obj
    for i, part in enumerate(path):
        if not dataclasses.is_dataclass(cur):
            raise ParameterError(f"{where}: {name!r}: {'.'.join(path[:i])!r} is a value, not a group")
        fields = {f.name: f for f in dataclasses.fields(cur)}
        if part not in fields:
            raise ParameterError(
                f"{where}: unknown parameter {name!r}: {type(cur).__name__} has no field {part!r}; "
                f"allowed: {sorted(fields)}"
            )
        if fields[part].metadata.get("static"):
            raise ParameterError(
                f"{where}: {name!r} is structure (static under jit), not a sweepable value; set it in the base world"
            )
        cur = getattr(cur, part)
    if dataclasses.is_dataclass(cur):
        raise ParameterError(f"{where}: {name!r} is a group of parameters; name one of its fields: {_leaf_paths(cur)}")
    if np.ndim(cur) != 0:
        raise ParameterError(f"{where}: {name!r} is an array of shape {np.shape(cur)}; only scalar fields can be swept")
    return cur


def resolve(name: str, world: Any, reference: Any, params_by_ctrl: dict[str, Any]) -> Target:
    """Resolve a parameter path against the base world, reference and every controller's parameters.

    Raises:
      ParameterError: unknown path, a structure field, an array field, or a
        controller parameter that one of the sweep's controllers does not have.
    """
    c = canonical(name)
    if c == "seed":
        return Target(c, "seed", ())
    if c == "x0":
        return Target(c, "x0", ())
    if c in DERIVED:
        return Target(c, "derived", tuple(c.split(".")))
    parts = tuple(c.split("."))
    if parts[0] == "params":
        if len(parts) < 2:
            raise ParameterError(f"sweep: {name!r} names no controller parameter")
        if parts[1:] == ("b_nominal",):
            for ctrl_name, params in params_by_ctrl.items():
                _nominal_b_field(params, ctrl_name)
            return Target(c, "nominal_b", ())
        for ctrl_name, params in params_by_ctrl.items():
            try:
                _walk(params, parts[1:], "sweep", name)
            except ParameterError as exc:
                raise ParameterError(f"sweep over {name!r}: controller {ctrl_name!r} cannot take it: {exc}") from None
        return Target(c, "params", parts[1:])
    if parts[0] == "reference":
        _walk(reference, parts[1:], "sweep", name)
        return Target(c, "reference", parts[1:])
    if parts[0] in {f.name for f in dataclasses.fields(world)}:
        _walk(world, parts, "sweep", name)
        return Target(c, "world", parts)
    raise ParameterError(
        f"sweep: unknown parameter {name!r}; paths start with plant., membrane., sensors., reference., "
        f"params. (controller), or are one of {list(DERIVED) + ['x0', 'seed']}"
    )


def _nominal_b_field(params: Any, ctrl_name: str = "") -> str:
    for f in NOMINAL_B_FIELDS:
        if hasattr(params, f):
            return f
    raise ParameterError(
        f"sweep over 'params.b_nominal': controller {ctrl_name!r} has no nominal b (none of {list(NOMINAL_B_FIELDS)}; "
        f"a model-free law?); its fields: {_leaf_paths(params)}"
    )


def _set(obj: Any, path: tuple[str, ...], value: Any) -> Any:
    if len(path) == 1:
        return dataclasses.replace(obj, **{path[0]: value})
    return dataclasses.replace(obj, **{path[0]: _set(getattr(obj, path[0]), path[1:], value)})


def apply_point(targets: Sequence[Target], row: Any, world: Any, params: Any, reference: Any, x0: Any):
    """Return ``(world, params, reference, x0)`` with the point ``row`` (one value per target) applied.

    Works on concrete numbers (validation) and on tracers (inside ``vmap``).
    Direct fields are set first, then the derived axes in the order
    ``a_hc`` (``gamma = 1.5 a_hc lambda``), ``thickness``, ``friction.level``.
    """
    derived = []
    for i, t in enumerate(targets):
        v = row[i]
        if t.kind == "world":
            world = _set(world, t.path, v)
        elif t.kind == "params":
            params = _set(params, t.path, v)
        elif t.kind == "nominal_b":
            params = _set(params, (_nominal_b_field(params),), v)
        elif t.kind == "reference":
            reference = _set(reference, t.path, v)
        elif t.kind == "x0":
            x0 = v
        elif t.kind == "derived":
            derived.append((_DERIVED_ORDER[t.name], t.name, v))
    for _, name, v in sorted(derived, key=lambda d: d[0]):
        mem, fr = world.membrane, world.plant.friction
        if name == "membrane.a_hc":
            world = world.replace(membrane=mem.replace(gamma=1.5 * v * mem.lam))
        elif name == "membrane.thickness":
            world = world.replace(membrane=mem.replace(lam=v * mem.lam, gamma=v * mem.gamma))
        elif name == "plant.friction.level":
            world = world.replace(plant=world.plant.replace(friction=fr.replace(F_c=v * fr.F_c, F_s=v * fr.F_s)))
    return world, params, reference, x0


# --------------------------------------------------------------------------- plan


@dataclasses.dataclass(frozen=True)
class SweepPlan:
    """A validated sweep, ready to run (built by :func:`plan`; nothing is compiled yet)."""

    config: SweepConfig
    design: Design
    targets: tuple[Target, ...]
    controllers: tuple[tuple[str, Any, Any], ...]  # (name, controller, params)
    world: Any
    reference: Any
    n_steps: int
    options: Any
    chunk_size: int
    n_devices: int
    bytes_per_point: int
    notes: tuple[str, ...]


def bytes_per_point(n_steps: int, itemsize: int, reference_swept: bool = False) -> int:
    """Estimated device memory of one point of a chunk, bytes.

    With ``record=False`` no trajectory is stored; what scales with the
    horizon is the ``(n_steps,)`` force-noise draw and the scan's transposed
    copy of it: XLA's memory analysis of a compiled chunk gives about two
    words per step (78.5 MiB for 1024 float64 runs of 5000 steps). The
    estimate is three words per step (50 % margin) plus 16 KiB for the carry,
    controller state and outputs. A swept reference adds its per-point
    ``(F_d, dF_d)`` tables, which the simulation evaluates before its loop
    (:func:`jaxforce.simulate`): two more words per step in the same memory
    analysis (156.7 MiB with ``reference.freq`` swept), estimated as three.
    """
    words = 3 + (3 if reference_swept else 0)
    return int(words * itemsize * n_steps + 16 * 1024)


def available_memory() -> int:
    """Bytes the sweep may use on one device: half the host's available memory on CPU,
    80 % of the accelerator's memory otherwise."""
    import jax

    dev = jax.local_devices()[0]
    if dev.platform != "cpu":
        try:
            stats = dev.memory_stats() or {}
            if "bytes_limit" in stats:
                return int(0.8 * (stats["bytes_limit"] - stats.get("bytes_in_use", 0)))
        except Exception:  # pragma: no cover - backends without memory_stats
            pass
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024 // 2
    except OSError:  # pragma: no cover - non-Linux
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES") // 2)


def build_design(config: SweepConfig) -> Design:
    """The design of ``config``: grid product times samples, seeds split off."""
    names, cols_grid, logs = [], [], []
    seen = set()
    for a in config.grid:
        c = canonical(a.name)
        if c in seen:
            raise ParameterError(f"sweep: parameter {a.name!r} appears twice")
        seen.add(c)
        names.append(c)
        cols_grid.append(np.asarray(a.values, dtype=float))
        logs.append(a.log)
    sampler = config.sampler
    if sampler not in ("none", "random", "lhs"):
        raise ParameterError(f"sweep: sampler {sampler!r} is unknown; allowed: ['lhs', 'none', 'random']")
    if sampler != "none":
        _check_count(f"sweep: --{sampler}", config.n_samples)
        if not config.ranges:
            raise ParameterError(f"sweep: --{sampler} {config.n_samples} needs at least one --range PATH=LO:HI")
    elif config.ranges:
        raise ParameterError("sweep: ranges were given but no sampler; add --random N or --lhs N")
    for r in config.ranges:
        c = canonical(r.name)
        if c == "seed":
            raise ParameterError("sweep: 'seed' can only be a grid axis (e.g. --grid seed=0:9:10)")
        if c in seen:
            raise ParameterError(f"sweep: parameter {r.name!r} appears twice")
        seen.add(c)
    n_grid = int(np.prod([len(c) for c in cols_grid])) if cols_grid else 1
    n_samp = config.n_samples if sampler != "none" else 1
    if n_grid * n_samp > MAX_POINTS:
        raise ParameterError(f"sweep: {n_grid * n_samp} points is more than {MAX_POINTS}; split the sweep")
    if cols_grid:
        mesh = np.meshgrid(*cols_grid, indexing="ij")
        grid = np.stack([m.ravel() for m in mesh], axis=1)
    else:
        grid = np.zeros((1, 0))
    if sampler != "none":
        rng = np.random.default_rng(config.seed)
        d = len(config.ranges)
        u = lhs(config.n_samples, d, rng) if sampler == "lhs" else rng.random((config.n_samples, d))
        samples = np.stack([r.scale(u[:, j]) for j, r in enumerate(config.ranges)], axis=1)
        names += [canonical(r.name) for r in config.ranges]
        logs += [r.log for r in config.ranges]
        values = np.concatenate(
            [np.repeat(grid, len(samples), axis=0), np.tile(samples, (len(grid), 1))], axis=1
        )
    else:
        values = grid
    if "seed" in names:
        j = names.index("seed")
        seeds = values[:, j]
        if np.any(seeds != np.round(seeds)) or np.any(seeds < 0) or np.any(seeds >= 2**31):
            raise ParameterError("sweep: seed values must be integers in [0, 2^31)")
        seeds = seeds.astype(np.int64)
        values = np.delete(values, j, axis=1)
        names.pop(j)
        logs.pop(j)
    else:
        if not isinstance(config.seed, (int, np.integer)) or not 0 <= config.seed < 2**31:
            raise ParameterError(f"sweep: seed = {config.seed!r} must be an integer in [0, 2^31)")
        seeds = np.full(len(values), config.seed, dtype=np.int64)
    return Design(tuple(names), np.ascontiguousarray(values, dtype=float), seeds, tuple(logs))


def plan(config: SweepConfig, *, n_devices: int | None = None) -> SweepPlan:
    """Validate ``config`` and build the design; everything that can be wrong is reported here,
    before anything is compiled.

    Raises:
      ParameterError: empty or inverted ranges, unknown parameter names, a
        parameter a controller does not have, out-of-range values, a wrong
        dtype for the current JAX precision, or a chunk that does not fit
        memory with ``too_large="refuse"``.
    """
    import jax

    from .. import io as io_mod
    from ..controllers import controller as get_controller
    from ..reference import Reference
    from ..simulate import SimOptions, n_steps_for
    from ..validation import check_choice, check_int, check_range
    from ..world.presets import world as make_world

    cfg = config
    check_choice("SweepConfig", "dtype", cfg.dtype, ("float32", "float64"))
    check_choice("SweepConfig", "too_large", cfg.too_large, ("shrink", "refuse"))
    x64 = bool(jax.config.jax_enable_x64)
    if (cfg.dtype == "float64") != x64:
        raise ParameterError(
            f"sweep: dtype {cfg.dtype} needs jax_enable_x64={cfg.dtype == 'float64'} (it is {x64}); "
            "the CLI sets it from --dtype, library users call jax.config.update('jax_enable_x64', ...) first"
        )
    check_int("SweepConfig", "chunk_size", cfg.chunk_size, 1, 10**7)
    check_range("SweepConfig", "cvar_alpha", cfg.cvar_alpha, 0.0, 1.0, hi_open=True)
    check_range("SweepConfig", "threshold", cfg.threshold)
    check_choice("SweepConfig", "metric", cfg.metric, METRIC_FIELDS)
    if cfg.heatmap_metric is not None:
        check_choice("SweepConfig", "heatmap_metric", cfg.heatmap_metric, METRIC_FIELDS)
    if not cfg.controllers:
        raise ParameterError("sweep: no controller given")

    base_world = make_world(cfg.world, cfg.membrane)
    reference = Reference(peak=cfg.peak, freq=cfg.freq, offset=cfg.offset, kind="sinusoid")
    options = SimOptions(record=False, force_limit=cfg.force_limit, effort_window=cfg.effort_window)
    n_steps = n_steps_for(cfg.duration, base_world)
    check_range("SweepConfig", "x0", cfg.x0, -1.0, 1.0)

    files = dict(cfg.params_files)
    ctrls = []
    for name in dict.fromkeys(cfg.controllers):
        ctrl = get_controller(name)
        if ctrl.name in [c[0] for c in ctrls]:
            continue
        if ctrl.name in files or name in files:
            _, params = io_mod.load_params(files.get(ctrl.name, files.get(name)), expect=ctrl.name)
        else:
            params = ctrl.default_params()
        ctrls.append((ctrl.name, ctrl, params))
    unknown_files = set(files) - {c[0] for c in ctrls} - set(cfg.controllers)
    if unknown_files:
        raise ParameterError(f"sweep: parameter files given for controllers not in the sweep: {sorted(unknown_files)}")

    design = build_design(cfg)
    params_by = {n: p for n, _, p in ctrls}
    targets = tuple(resolve(n, base_world, reference, params_by) for n in design.names)
    names = [t.name for t in targets]
    if "membrane.a_hc" in names and "membrane.gamma" in names:
        raise ParameterError("sweep: membrane.a_hc sets gamma; do not sweep membrane.gamma with it")
    _validate_values(design, targets, base_world, reference, ctrls, cfg.x0)

    if cfg.heatmap is not None:
        if len(cfg.heatmap) != 2:
            raise ParameterError(f"sweep: heatmap needs two axes; got {list(cfg.heatmap)}")
        for h in cfg.heatmap:
            if canonical(h) not in names and canonical(h) != "seed":
                raise ParameterError(f"sweep: heatmap axis {h!r} is not an axis of this sweep; axes: {names}")

    ndev = n_devices or len(jax.devices())
    itemsize = 8 if cfg.dtype == "float64" else 4
    bpp = bytes_per_point(n_steps, itemsize, any(t.kind == "reference" for t in targets))
    notes = []
    chunk = min(cfg.chunk_size, design.n)
    limit = available_memory() if cfg.memory_limit is None else float(cfg.memory_limit)
    on_cpu = jax.local_devices()[0].platform == "cpu"
    # Host devices share one memory; accelerators each hold chunk / n_devices points.
    per_dev = lambda c: (c if on_cpu else _round_up(c, ndev) // ndev) * bpp
    if per_dev(chunk) > limit:
        fit = int(limit // bpp) * (1 if on_cpu else ndev)
        msg = (
            f"chunk of {chunk} points needs about {per_dev(chunk) / 2**20:.0f} MiB "
            f"({bpp / 2**10:.0f} KiB per point for {n_steps} steps) but the memory limit is {limit / 2**20:.0f} MiB"
        )
        if cfg.too_large == "refuse" or fit < 1:
            raise ParameterError(f"sweep: {msg}; lower --chunk-size to at most {max(fit, 0)}")
        chunk = fit
        notes.append(f"{msg}: chunk size shrunk to {chunk}")
        warnings.warn(notes[-1], SweepWarning, stacklevel=2)
    chunk = _round_up(chunk, ndev)
    return SweepPlan(cfg, design, targets, tuple(ctrls), base_world, reference, n_steps, options, chunk, ndev, bpp, tuple(notes))


def _round_up(n: int, m: int) -> int:
    return -(-n // m) * m


def _validate_values(design: Design, targets, world, reference, ctrls, x0) -> None:
    """Range-check the design by building concrete objects at the extreme points of every axis."""
    from ..validation import check_range

    for t, col in zip(targets, design.values.T):
        if t.name == "membrane.a_hc":
            check_range("sweep", t.name, col, 0.0)
        elif t.name in ("membrane.thickness", "plant.friction.level"):
            check_range("sweep", t.name, col, 0.0, lo_open=t.name == "membrane.thickness")
        elif t.kind == "x0":
            check_range("sweep", t.name, col, -1.0, 1.0)
    if design.n == 0:
        return
    idx = {0}
    for j in range(design.values.shape[1]):
        idx.add(int(np.argmin(design.values[:, j])))
        idx.add(int(np.argmax(design.values[:, j])))
    for i in sorted(idx):
        row = [np.float64(v) for v in design.values[i]]
        for name, _, params in ctrls:
            try:
                apply_point(targets, row, world, params, reference, x0)
            except ParameterError as exc:
                point = ", ".join(f"{t.name}={v:g}" for t, v in zip(targets, row))
                raise ParameterError(f"sweep point ({point}) for {name!r}: {exc}") from None


# --------------------------------------------------------------------------- evaluation


def _fingerprint(p: SweepPlan, name: str, params: Any) -> str:
    blob = {
        "controller": name,
        "params": to_dict(params),
        "world": _full_dict(p.world),
        "reference": _full_dict(p.reference),
        "n_steps": p.n_steps,
        "options": dataclasses.asdict(p.options),
        "x0": p.config.x0,
        "dtype": p.config.dtype,
        "names": list(p.design.names),
    }
    h = hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode())
    h.update(np.ascontiguousarray(p.design.values).tobytes())
    h.update(np.ascontiguousarray(p.design.seeds).tobytes())
    return h.hexdigest()[:32]


def _full_dict(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _full_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    return to_dict(obj)


class _ChunkRunner:
    """The compiled, sharded chunk function of one controller (a :class:`jaxforce.batch.Sharded`)."""

    def __init__(self, p: SweepPlan, ctrl: Any, params: Any):
        import jax

        from ..analysis.metrics import from_accumulators
        from ..batch import Sharded
        from ..simulate import simulate

        targets, world, ref, x0 = p.targets, p.world, p.reference, p.config.x0
        n_steps, options = p.n_steps, p.options

        def point(row, seed):
            w, prm, r, x = apply_point(targets, row, world, params, ref, x0)
            key = jax.random.PRNGKey(seed)
            res = simulate(ctrl, prm, w, r, key, n_steps=n_steps, x0=x, options=options, allow_unstable=True)
            m = from_accumulators(res.acc)
            return {**m._asdict(), "status_code": res.status.code, "status_step": res.status.step}

        dtype = np.float64 if p.config.dtype == "float64" else np.float32
        self.runner = Sharded(point, [(dtype, (len(targets),)), (np.int32, ())], p.chunk_size)
        self.compile_s, self.memory = self.runner.compile_s, self.runner.memory

    def __call__(self, rows: np.ndarray, seeds: np.ndarray) -> dict[str, np.ndarray]:
        return self.runner(rows, seeds)


_RUNNERS: dict[str, _ChunkRunner] = {}
_MAX_RUNNERS = 8


def _runner(p: SweepPlan, name: str, ctrl: Any, params: Any) -> tuple[_ChunkRunner, bool]:
    """A compiled chunk function, cached on everything it depends on except the design values
    (so a second sweep with the same structure and new values does not recompile)."""
    import jax

    from ..batch import group_size

    blob = {
        "controller": name, "ctrl": repr(ctrl), "params": to_dict(params), "world": _full_dict(p.world),
        "reference": _full_dict(p.reference), "n_steps": p.n_steps, "options": dataclasses.asdict(p.options),
        "x0": p.config.x0, "dtype": p.config.dtype, "targets": [t.name for t in p.targets],
        "chunk": p.chunk_size, "devices": [str(d) for d in jax.devices()], "group": group_size(),
    }
    key = hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()
    if key in _RUNNERS:
        return _RUNNERS[key], False
    r = _ChunkRunner(p, ctrl, params)
    if len(_RUNNERS) >= _MAX_RUNNERS:
        _RUNNERS.pop(next(iter(_RUNNERS)))
    _RUNNERS[key] = r
    return r, True


def _chunk_path(out: Path, name: str, start: int, stop: int) -> Path:
    return out / "chunks" / f"{name}-{start:09d}-{stop:09d}.npz"


def _load_chunk(path: Path, fingerprint: str) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["fingerprint"]) != fingerprint:
                return None
            return {k: z[k] for k in z.files if k != "fingerprint"}
    except Exception:  # a torn or foreign file: recompute it
        return None


@dataclasses.dataclass
class SweepResult:
    """Result of :func:`run_sweep`.

    Attributes:
      table: columns of the point table (see :func:`point_table`), one row per (controller, point).
      summary: per-controller statistics (:func:`summarize`).
      plan: the :class:`SweepPlan` that ran.
      n_computed, n_reused: chunks computed now and reused from the output folder.
      compile_s: compile time, s (all controllers); run_s: evaluation time, s.
      memory: XLA's memory analysis of the compiled chunk, bytes.
      out_dir: the output folder (``None``: nothing written).
    """

    table: dict[str, np.ndarray]
    summary: dict
    plan: SweepPlan
    n_computed: int
    n_reused: int
    compile_s: float
    run_s: float
    memory: dict
    out_dir: Path | None

    @property
    def throughput(self) -> float:
        """Simulations per second of evaluation time (computed chunks only, compile excluded)."""
        return self.n_simulated / self.run_s if self.run_s > 0 else float("nan")

    n_simulated: int = 0


def run_sweep(
    config: SweepConfig | SweepPlan,
    out_dir: str | os.PathLike | None = None,
    *,
    resume: bool = True,
    progress: bool = True,
    write_outputs: bool = True,
) -> SweepResult:
    """Run a sweep chunk by chunk.

    Args:
      config: a :class:`SweepConfig` (validated by :func:`plan`) or a plan.
      out_dir: folder for chunk files, the point table (``points.csv``,
        ``points.npz``), ``summary.json``, heatmaps and ``manifest.json``;
        ``None`` keeps everything in memory.
      resume: reuse chunk files of the same sweep found in ``out_dir``.
      progress: show a tqdm bar per controller with throughput.
      write_outputs: write table, summary, heatmaps and manifest (chunks are
        always written when ``out_dir`` is given).

    Returns:
      :class:`SweepResult`.
    """
    import jax

    p = config if isinstance(config, SweepPlan) else plan(config)
    out = None
    lead = jax.process_index() == 0
    if out_dir is not None:
        from ..io import ensure_writable_dir

        out = ensure_writable_dir(out_dir)
    design, B = p.design, p.chunk_size
    bounds = [(s, min(s + B, design.n)) for s in range(0, design.n, B)]
    results: dict[str, dict[str, np.ndarray]] = {}
    n_comp = n_reuse = n_sim = 0
    compile_s = run_s = 0.0
    memory: dict = {}
    for name, ctrl, params in p.controllers:
        fp = _fingerprint(p, name, params)
        done = {}
        if out is not None and resume:
            for s, e in bounds:
                got = _load_chunk(_chunk_path(out, name, s, e), fp)
                if got is not None and len(got["status_code"]) == e - s:
                    done[s] = got
            if jax.process_count() > 1:
                # Process 0 decides, so that every process skips the same chunks; a process
                # that cannot see a skipped chunk's file holds placeholders (only process 0 writes).
                from jax.experimental import multihost_utils

                flags = np.array([s in done for s, _ in bounds])
                flags = np.asarray(multihost_utils.broadcast_one_to_all(flags))
                done = {s: done.get(s) or _placeholder(e - s) for (s, e), f in zip(bounds, flags) if f}
        runner = None
        parts = []
        bar = _progress(progress and lead, total=design.n, desc=f"sweep {name}")
        for s, e in bounds:
            if s in done:
                parts.append(done[s])
                n_reuse += 1
                bar.update(e - s)
                continue
            if runner is None:
                runner, fresh = _runner(p, name, ctrl, params)
                compile_s += runner.compile_s if fresh else 0.0
                memory = runner.memory
            rows = design.values[s:e]
            seeds = design.seeds[s:e]
            pad = B - (e - s)
            if pad:  # repeat the last point: valid parameters, same compiled shape
                rows = np.concatenate([rows, np.repeat(rows[-1:], pad, axis=0)])
                seeds = np.concatenate([seeds, np.repeat(seeds[-1:], pad)])
            t0 = time.perf_counter()
            res = runner(rows, seeds)
            run_s += time.perf_counter() - t0
            res = {k: v[: e - s] for k, v in res.items()}
            if out is not None and lead:
                atomic_savez(_chunk_path(out, name, s, e), **res, fingerprint=np.array(fp))
            parts.append(res)
            n_comp += 1
            n_sim += e - s
            bar.update(e - s)
            if run_s > 0:
                bar.set_postfix_str(f"{n_sim / run_s:.0f} sim/s")
        bar.close()
        results[name] = {k: np.concatenate([q[k] for q in parts]) for k in parts[0]} if parts else {}
    table = point_table(p, results)
    summary = summarize(table, p.config.metric, p.config.threshold, p.config.cvar_alpha)
    r = SweepResult(table, summary, p, n_comp, n_reuse, compile_s, run_s, memory, out, n_sim)
    if out is not None and write_outputs and lead:
        write_outputs_to(r, out)
    return r


def _placeholder(n: int) -> dict[str, np.ndarray]:
    out = {m: np.full(n, np.nan) for m in METRIC_FIELDS}
    return {**out, "status_code": np.full(n, -1, np.int32), "status_step": np.full(n, -1, np.int32)}


def _progress(enabled: bool, total: int, desc: str):
    if enabled:
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, unit="sim", dynamic_ncols=True)

    class _Null:
        def update(self, n): ...
        def set_postfix_str(self, s): ...
        def close(self): ...

    return _Null()


# --------------------------------------------------------------------------- table and summary


def point_table(p: SweepPlan, results: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One row per (controller, point): ``controller``, ``point``, the parameter columns, ``seed``,
    the metrics (NaN where the run diverged), ``hurwitz`` (1/0, -1 where the controller has no
    feedback gains), ``status`` (``ok``/``diverged``), ``status_code``, ``diverged_step`` (-1 if ok)
    and ``reason``."""
    from ..simulate import OK, STATUS_NAMES

    cols: dict[str, list] = {}
    n = p.design.n
    for name, _, params in p.controllers:
        res = results[name]
        ok = res["status_code"] == OK
        cols.setdefault("controller", []).append(np.full(n, name))
        cols.setdefault("point", []).append(np.arange(n))
        for j, c in enumerate(p.design.names):
            cols.setdefault(c, []).append(p.design.values[:, j])
        cols.setdefault("seed", []).append(p.design.seeds)
        for m in METRIC_FIELDS:
            cols.setdefault(m, []).append(np.where(ok, res[m].astype(float), np.nan))
        cols.setdefault("hurwitz", []).append(_hurwitz_column(p, params))
        cols.setdefault("status", []).append(np.where(ok, "ok", "diverged"))
        cols.setdefault("status_code", []).append(res["status_code"].astype(np.int64))
        cols.setdefault("diverged_step", []).append(np.where(ok, -1, res["status_step"]).astype(np.int64))
        cols.setdefault("reason", []).append(
            np.array([STATUS_NAMES.get(int(c), "unknown") for c in res["status_code"]], dtype=object).astype(str)
        )
    return {k: np.concatenate(v) for k, v in cols.items()}


def _hurwitz_column(p: SweepPlan, params: Any) -> np.ndarray:
    """Property 1 per point, vectorised over the design's controller-parameter columns."""
    from ..analysis.stability import hurwitz

    n = p.design.n
    gains = getattr(params, "gains", None)
    if gains is None or not all(hasattr(gains, f) for f in ("mu", "alpha", "beta")):
        return np.full(n, -1, dtype=np.int64)
    cols = {t.path[1]: p.design.values[:, j] for j, t in enumerate(p.targets) if t.kind == "params" and t.path[0] == "gains"}
    g = type("Gains", (), {})()
    for f in ("mu", "alpha", "beta"):
        setattr(g, f, cols.get(f, np.full(n, float(np.asarray(getattr(gains, f))))))
    return np.asarray(hurwitz(g), dtype=np.int64).reshape(n)


def _stats(x: np.ndarray, alpha: float, higher_is_worse: bool = True) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"mean": math.nan, "median": math.nan, "std": math.nan, "worst": math.nan, "cvar": math.nan, "n": 0}
    srt = np.sort(x) if higher_is_worse else np.sort(x)[::-1]
    k = max(1, int(math.ceil((1.0 - alpha) * len(x))))
    return {
        "mean": float(np.mean(x)),
        "median": float(np.median(x)),
        "std": float(np.std(x)),
        "worst": float(srt[-1]),
        "cvar": float(np.mean(srt[-k:])),
        "n": int(len(x)),
    }


def summarize(table: dict[str, np.ndarray], metric: str = "maxae", threshold: float = 0.02, alpha: float = 0.9) -> dict:
    """Per-controller statistics over the ok points.

    Failed (diverged) points are counted (``n_failed``, their indices in
    ``failed_points``) and excluded from every statistic. ``pass_rate`` is the
    fraction of *all* points that are ok and meet ``metric <= threshold``
    (a diverged point fails). ``cvar`` is the mean of the worst
    ``ceil((1 - alpha) n)`` ok points (for ``thm1_fraction`` the lowest).
    """
    out = {}
    for name in dict.fromkeys(table["controller"].tolist()):
        sel = table["controller"] == name
        ok = table["status"][sel] == "ok"
        vals = table[metric][sel]
        passed = ok & (vals <= threshold)
        hz = table["hurwitz"][sel]
        out[name] = {
            "n_points": int(sel.sum()),
            "n_ok": int(ok.sum()),
            "n_failed": int((~ok).sum()),
            "failed_points": table["point"][sel][~ok][:50].tolist(),
            "criterion": f"{metric} <= {threshold:g}",
            "n_pass": int(passed.sum()),
            "pass_rate": float(passed.mean()) if len(passed) else math.nan,
            "pass_rate_of_ok": float(passed[ok].mean()) if ok.any() else math.nan,
            "n_not_hurwitz": int((hz == 0).sum()),
            "cvar_alpha": alpha,
            "stats": {m: _stats(table[m][sel][ok], alpha, m != "thm1_fraction") for m in SUMMARY_METRICS},
        }
    return out


def format_summary(summary: dict) -> str:
    """A plain-text table of :func:`summarize`'s output."""
    lines = []
    hdr = f"{'controller':<12} {'points':>7} {'ok':>7} {'failed':>7} {'pass':>7}  {'metric':<10} {'mean':>10} {'median':>10} {'worst':>10} {'CVaR':>10}"
    lines.append(hdr)
    lines.append("-" * len(hdr))
    for name, s in summary.items():
        first = True
        for m, st in s["stats"].items():
            head = (
                f"{name:<12} {s['n_points']:>7} {s['n_ok']:>7} {s['n_failed']:>7} {100 * s['pass_rate']:>6.1f}%"
                if first else " " * 45
            )
            lines.append(f"{head}  {m:<10} {st['mean']:>10.4g} {st['median']:>10.4g} {st['worst']:>10.4g} {st['cvar']:>10.4g}")
            first = False
        lines.append(f"{'':<12} pass criterion {s['criterion']}; statistics over ok points only; CVaR at alpha = {s['cvar_alpha']}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- files


def write_csv(path: str | os.PathLike, table: dict[str, np.ndarray]) -> None:
    """Write the point table as CSV (floats with 17 significant digits, so it round-trips)."""
    import csv
    import io as _io

    keys = list(table)
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys)
    cols = [table[k] for k in keys]
    fmt = [(lambda v: repr(float(v))) if np.asarray(c).dtype.kind == "f" else str for c in cols]
    for i in range(len(cols[0]) if cols else 0):
        w.writerow([f(c[i]) for f, c in zip(fmt, cols)])
    from ..io import atomic_write_text

    atomic_write_text(path, buf.getvalue())


def read_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a point table written by :func:`write_csv` (types restored per column)."""
    import csv

    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ParameterError(f"{str(path)!r} is empty")
    keys, data = rows[0], rows[1:]
    out = {}
    for j, k in enumerate(keys):
        col = [r[j] for r in data]
        out[k] = _typed(k, col)
    return out


_STR_COLUMNS = ("controller", "status", "reason")
_INT_COLUMNS = ("point", "seed", "hurwitz", "status_code", "diverged_step")


def _typed(key: str, col: list[str]) -> np.ndarray:
    if key in _STR_COLUMNS:
        return np.array(col, dtype=str)
    if key in _INT_COLUMNS:
        return np.array([int(v) for v in col], dtype=np.int64)
    return np.array([float(v) for v in col], dtype=float)


def save_npz(path: str | os.PathLike, table: dict[str, np.ndarray]) -> None:
    """Write the point table as NPZ (atomic)."""
    atomic_savez(Path(path), **{k: np.asarray(v) for k, v in table.items()})


def load_table(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read ``points.npz`` or ``points.csv``."""
    p = Path(path)
    if p.suffix == ".npz":
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    return read_csv(p)


def write_outputs_to(r: SweepResult, out: Path) -> list[Path]:
    """Write ``points.csv`` (up to :data:`CSV_MAX_ROWS` rows), ``points.npz``, ``summary.json``, ``summary.txt``, heatmaps and ``manifest.json``."""
    from ..io import atomic_write_text, manifest, write_json

    p = r.plan
    written = []
    n_rows = len(r.table["point"])
    if n_rows <= CSV_MAX_ROWS:
        write_csv(out / "points.csv", r.table)
        written.append(out / "points.csv")
    else:
        warnings.warn(f"{n_rows} rows: points.csv skipped (over {CSV_MAX_ROWS}); use points.npz", SweepWarning, stacklevel=2)
    save_npz(out / "points.npz", r.table)
    write_json(out / "summary.json", r.summary)
    atomic_write_text(out / "summary.txt", format_summary(r.summary) + "\n")
    written += [out / "points.npz", out / "summary.json", out / "summary.txt"]
    axes = heatmap_axes(p)
    if axes is not None:
        metric = p.config.heatmap_metric or p.config.metric
        path = out / f"heatmap_{metric}.png"
        plot_heatmap(r.table, metric, axes[0], axes[1], path, log=(_is_log(p, axes[0]), _is_log(p, axes[1])))
        written.append(path)
    import jax

    man = manifest(
        p.config.as_dict(),
        seed=p.config.seed,
        n_points=p.design.n,
        axes=list(p.design.names),
        controllers={n: to_dict(prm) for n, _, prm in p.controllers},
        chunk_size=p.chunk_size,
        n_devices=p.n_devices,
        process_count=jax.process_count(),
        bytes_per_point_estimate=p.bytes_per_point,
        compiled_memory=r.memory,
        notes=list(p.notes),
        n_computed_chunks=r.n_computed,
        n_reused_chunks=r.n_reused,
        compile_s=r.compile_s,
        run_s=r.run_s,
        throughput_sims_per_s=r.throughput,
    )
    write_json(out / "manifest.json", man)
    written.append(out / "manifest.json")
    return written


def heatmap_axes(p: SweepPlan) -> tuple[str, str] | None:
    if p.config.heatmap is not None:
        return canonical(p.config.heatmap[0]), canonical(p.config.heatmap[1])
    names = list(p.design.names)
    if len(names) >= 2:
        return names[0], names[1]
    return None


def _is_log(p: SweepPlan, name: str) -> bool:
    return name in p.design.names and p.design.log[p.design.names.index(name)]


def plot_heatmap(
    table: dict[str, np.ndarray],
    metric: str,
    x: str,
    y: str,
    path: str | os.PathLike,
    *,
    log: tuple[bool, bool] = (False, False),
    bins: int = 24,
) -> None:
    """Heatmap of ``metric`` over axes ``x`` and ``y``, one panel per controller (shared colour scale).

    Grid designs (at most 64 distinct values per axis) are shown cell by cell;
    sampled designs are binned. A cell is the mean over the ok points in it
    (other axes and seeds averaged); cells where every point diverged are
    marked with a cross.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ctrls = list(dict.fromkeys(table["controller"].tolist()))
    cells = []
    for c in ctrls:
        sel = table["controller"] == c
        cells.append(_cells(table[x][sel], table[y][sel], table[metric][sel], table["status"][sel] == "ok", log, bins))
    finite = np.concatenate([z[np.isfinite(z)].ravel() for _, _, z, _ in cells] + [np.array([])])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    fig, axs = plt.subplots(1, len(ctrls), figsize=(4.2 * len(ctrls) + 1.0, 3.8), squeeze=False, sharey=True)
    im = None
    for ax, c, (xe, ye, z, failed) in zip(axs[0], ctrls, cells):
        im = ax.pcolormesh(xe, ye, z.T, vmin=vmin, vmax=vmax, cmap="viridis", shading="flat")
        xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
        fi, fj = np.nonzero(failed)
        if len(fi):
            ax.plot(xc[fi], yc[fj], "rx", ms=6, label="all diverged")
            ax.legend(loc="upper right", fontsize=7)
        ax.set_xscale("log" if log[0] else "linear")
        ax.set_yscale("log" if log[1] else "linear")
        ax.set_title(c)
        ax.set_xlabel(x)
    axs[0][0].set_ylabel(y)
    fig.colorbar(im, ax=axs[0].tolist(), label=metric)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _edges(v: np.ndarray, log: bool, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell edges and the cell index of every value."""
    u = np.unique(v)
    f = (np.log if log else (lambda a: a))
    g = (np.exp if log else (lambda a: a))
    if len(u) <= 64:
        c = f(u)
        if len(c) == 1:
            e = np.array([c[0] - 0.5, c[0] + 0.5]) if not log else np.array([c[0] - 0.1, c[0] + 0.1])
        else:
            mid = 0.5 * (c[1:] + c[:-1])
            e = np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])
        return g(e), np.searchsorted(u, v)
    e = np.linspace(f(u[0]), f(u[-1]), bins + 1)
    return g(e), np.clip(np.searchsorted(e, f(v), side="right") - 1, 0, bins - 1)


def _cells(x, y, z, ok, log, bins):
    xe, xi = _edges(x, log[0], bins)
    ye, yi = _edges(y, log[1], bins)
    shape = (len(xe) - 1, len(ye) - 1)
    s = np.zeros(shape)
    n = np.zeros(shape)
    tot = np.zeros(shape)
    np.add.at(tot, (xi, yi), 1)
    np.add.at(s, (xi[ok], yi[ok]), z[ok])
    np.add.at(n, (xi[ok], yi[ok]), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, s / np.where(n > 0, n, 1), np.nan)
    return xe, ye, mean, (tot > 0) & (n == 0)


def params_files_from_paths(paths: Iterable[str | os.PathLike]) -> tuple[tuple[str, str], ...]:
    """``((controller, path), ...)`` for ``[NAME=]FILE`` parameter arguments, each keyed by the controller
    its file names (``NAME=``, as in ``jaxforce experiment``, insists on that controller)."""
    from ..io import load_params_spec

    out = []
    for spec in paths:
        name, _, path = load_params_spec(spec)
        out.append((name, path))
    return tuple(out)
