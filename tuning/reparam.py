"""Constrained gains by construction: an unconstrained vector ``z`` mapped onto a controller's parameters.

A tuned parameter is named by its dotted path in the controller's parameter
dataclass (``"gains.mu"``, ``"rbf.kappa"``, ``"smc.theta"``, ``"rbf.widths"``;
the short forms ``mu``, ``kappa``, ... are accepted when the leaf name is
unique), so the same code tunes any controller whose parameters are
:mod:`jaxforce` pytree dataclasses, the baselines included.

Transforms (``z`` is what Adam sees; every value of ``z`` is admissible):

* ``log``: ``p = exp(z)`` for positive gains (alpha, beta, kappa, rho, theta,
  widths, filter cutoffs). A step in ``z`` is a *relative* change of the gain,
  so one learning rate serves kappa ~ 1e4-1e6, rho ~ 1e3-1e5 and alpha ~ 1e-2
  alike (the sliding variable ``s = e^T P B`` is of order 1e-5, which is why
  kappa and rho are that large).
* ``shifted_log``: ``p = -1 + exp(z)`` for ``gains.mu`` of the learning
  controller: with ``alpha, beta > 0`` from ``log`` this makes
  ``k_mu = (1 + mu)/alpha > 0`` and ``k_beta = beta/alpha > 0``, i.e.
  ``s^2 + k_mu s + k_beta`` Hurwitz (Property 1) for every ``z``.
* ``identity``: ``p = z`` (RBF centres, signed gains).
* with user bounds ``[lo, hi]`` the same maps become bounded:
  ``log`` -> ``exp(log lo + (log hi - log lo) sigmoid(z))``, ``shifted_log``
  likewise on ``1 + mu``, ``identity`` -> ``lo + (hi - lo) sigmoid(z)``.

Array-valued leaves (centres ``(n, 3)``, widths ``(n,)``) are tuned
element-wise with the same transform.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import jaxforce
from jaxforce import ParameterError
from jaxforce.paths import get_path, leaf_paths, set_paths
from jaxforce.paths import resolve_path as _resolve

TRANSFORMS = ("auto", "log", "shifted_log", "identity")

# Leaves of the learning controller that must stay positive (tuned in log space).
_POSITIVE = {"alpha", "beta", "kappa", "rho", "theta", "widths", "fc_F", "fc_x", "v_proj", "w_max", "b_hat", "q", "scale"}


class Spec(NamedTuple):
    """One tuned leaf: dotted ``path``, resolved ``transform`` and optional bounds (``None``: unbounded)."""

    path: str
    transform: str
    lo: float | None = None
    hi: float | None = None


def resolve_path(params: Any, name: str) -> str:
    """The full dotted path for ``name`` (``"kappa"`` -> ``"rbf.kappa"``); ParameterError if unknown or ambiguous."""
    return _resolve(params, name, where="tune")


def _auto_transform(params: Any, path: str, value: np.ndarray) -> str:
    leaf = path.split(".")[-1]
    if path == "gains.mu" and isinstance(params, jaxforce.LearningParams):
        return "shifted_log"
    if leaf in _POSITIVE or (value.size and np.all(value > 0) and leaf != "centres"):
        return "log"
    return "identity"


def make_spec(params: Any, name: str, transform: str = "auto", lo: float | None = None, hi: float | None = None) -> Spec:
    """Validate one tuned parameter against ``params`` (Python-time: before any compile)."""
    path = resolve_path(params, name)
    value = np.asarray(get_path(params, path), dtype=float)
    if transform not in TRANSFORMS:
        raise ParameterError(f"tune: transform of {path!r} = {transform!r} is not one of {list(TRANSFORMS)}")
    if transform == "auto":
        transform = _auto_transform(params, path, value)
    for side, b in (("lo", lo), ("hi", hi)):
        if b is None:
            continue
        try:
            arr = np.asarray(b, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or not np.all(np.isfinite(arr)):
            raise ParameterError(f"tune: bound {side} of {path!r} = {b!r} must be a finite number")
        if arr.ndim and np.broadcast_shapes(arr.shape, value.shape) != value.shape:
            raise ParameterError(f"tune: bound {side} of {path!r} has shape {arr.shape}; allowed: a number or "
                                 f"an array broadcastable to the parameter's shape {value.shape}")
    if (lo is None) != (hi is None):
        raise ParameterError(f"tune: {path!r} needs both bounds lo and hi, or neither (got lo={lo}, hi={hi})")
    if lo is not None:
        alo, ahi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        if not np.all(alo < ahi):
            raise ParameterError(f"tune: bounds of {path!r} are inverted or empty: lo = {_fmt(lo)} >= hi = {_fmt(hi)}")
        floor = {"log": 0.0, "shifted_log": -1.0}.get(transform)
        if floor is not None and np.any(alo <= floor):
            raise ParameterError(
                f"tune: lower bound of {path!r} = {_fmt(lo)} must be > {floor:g} for the {transform} transform"
            )
        bad = (value < alo) | (value > ahi)
        if np.any(bad):
            i = int(np.flatnonzero(np.broadcast_to(bad, value.shape).ravel())[0])
            raise ParameterError(
                f"tune: start value of {path!r} = {value.ravel()[i]:g} (element {i}) is outside its bounds "
                f"[{_fmt(lo)}, {_fmt(hi)}]"
            )
    if transform == "log" and np.any(value <= 0):
        raise ParameterError(f"tune: {path!r} = {value.ravel()[0]:g} must be > 0 to be tuned in log space")
    if transform == "shifted_log" and np.any(value <= -1):
        raise ParameterError(f"tune: {path!r} = {value.ravel()[0]:g} must be > -1 (Hurwitz) for shifted_log")
    return Spec(path, transform, _bound(lo), _bound(hi))


def _fmt(b) -> str:
    a = np.asarray(b, dtype=float)
    return f"{float(a):g}" if a.ndim == 0 else f"array{a.shape} in [{a.min():g}, {a.max():g}]"


def _bound(b):
    """A bound as stored in a :class:`Spec`: a float, a nested tuple (array bounds) or None."""
    if b is None:
        return None
    a = np.asarray(b, dtype=float)
    if a.ndim == 0:
        return float(a)
    tup = lambda x: tuple(tup(y) for y in x) if isinstance(x, list) else x
    return tup(a.tolist())


def _logit(u):
    u = np.clip(u, 1e-12, 1 - 1e-12)
    return np.log(u) - np.log1p(-u)


def _forward(spec: Spec, z):
    t = spec.transform
    if spec.lo is None:
        if t == "log":
            return jnp.exp(z)
        if t == "shifted_log":
            return -1.0 + jnp.exp(z)
        return z
    lo, hi = np.asarray(spec.lo, dtype=float), np.asarray(spec.hi, dtype=float)
    sig = jax.nn.sigmoid(z)
    if t == "log":
        v = jnp.exp(np.log(lo) + (np.log(hi) - np.log(lo)) * sig)
    elif t == "shifted_log":
        v = -1.0 + jnp.exp(np.log1p(lo) + (np.log1p(hi) - np.log1p(lo)) * sig)
    else:
        v = lo + (hi - lo) * sig
    return jnp.clip(v, lo, hi)  # rounding of exp/log may overshoot a bound by an ulp


def _inverse(spec: Spec, p: np.ndarray) -> np.ndarray:
    t = spec.transform
    p = np.asarray(p, dtype=float)
    if spec.lo is None:
        if t == "log":
            return np.log(p)
        if t == "shifted_log":
            return np.log1p(p)
        return p
    lo, hi = np.asarray(spec.lo, dtype=float), np.asarray(spec.hi, dtype=float)
    if t == "log":
        return _logit((np.log(p) - np.log(lo)) / (np.log(hi) - np.log(lo)))
    if t == "shifted_log":
        return _logit((np.log1p(p) - np.log1p(lo)) / (np.log1p(hi) - np.log1p(lo)))
    return _logit((p - lo) / (hi - lo))


def at_bound(spec: Spec, value, rtol: float = 1e-3) -> str | None:
    """``"lower"``/``"upper"`` when a bounded scalar parameter sits within ``rtol`` of the range at a bound
    (the sigmoid is saturated there, so its gradient in ``z`` vanishes), else None."""
    if spec.lo is None or np.ndim(spec.lo) or np.size(value) != 1:
        return None
    lo, hi, v = float(spec.lo), float(spec.hi), float(np.asarray(value))
    if spec.transform == "log":
        lo, hi, v = math.log(lo), math.log(hi), math.log(max(v, 1e-300))
    span = hi - lo
    if v - lo <= rtol * span:
        return "lower"
    if hi - v <= rtol * span:
        return "upper"
    return None


@dataclasses.dataclass(frozen=True)
class Reparam:
    """Map between unconstrained ``z`` (a dict path -> array) and a controller's parameters.

    Attributes:
      base: the parameters the untuned leaves keep (and the start point).
      specs: the tuned leaves.
    """

    base: Any
    specs: tuple[Spec, ...]

    @classmethod
    def build(cls, base: Any, entries: list[dict] | list[str]) -> Reparam:
        """``entries``: names, or dicts ``{"name": ..., "transform": ..., "lo": ..., "hi": ...}``."""
        if not entries:
            raise ParameterError("tune: no parameters to tune (tune.params is empty)")
        specs = []
        for e in entries:
            e = {"name": e} if isinstance(e, str) else dict(e)
            unknown = set(e) - {"name", "transform", "lo", "hi"}
            if unknown or "name" not in e:
                raise ParameterError(f"tune: parameter entry {e!r} needs 'name' and allows transform, lo, hi")
            s = make_spec(base, e["name"], e.get("transform", "auto"), e.get("lo"), e.get("hi"))
            if any(t.path == s.path for t in specs):  # two names of one leaf ("mu", "gains.mu") count too
                raise ParameterError(f"tune: parameter {s.path!r} is listed twice")
            specs.append(s)
        return cls(base, tuple(specs))

    @property
    def names(self) -> list[str]:
        return [s.path for s in self.specs]

    def init(self, params: Any | None = None) -> dict[str, np.ndarray]:
        """``z`` for ``params`` (default: ``base``)."""
        params = self.base if params is None else params
        dtype = jnp.result_type(float)
        return {s.path: jnp.asarray(_inverse(s, get_path(params, s.path)), dtype=dtype) for s in self.specs}

    def values(self, z: dict) -> dict[str, Any]:
        """Constrained values by path (traceable)."""
        return {s.path: _forward(s, z[s.path]) for s in self.specs}

    def to_params(self, z: dict) -> Any:
        """The controller parameters for ``z`` (traceable; concrete ``z`` gives checked concrete params)."""
        return set_paths(self.base, self.values(z))

    def with_leaf(self, params: Any, path: str, value: Any) -> Any:
        return set_paths(params, {path: value})
