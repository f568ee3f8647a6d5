"""What a design column addresses, and how a point is applied to the world, parameters and reference.

A column is named by a dotted path (:mod:`jaxforce.paths`) into one of the
trees a run takes:

* ``plant.*``, ``membrane.*``, ``sensors.*``: a scalar field of :class:`jaxforce.World`;
* ``params.*``: a scalar field of the controller's parameters (every
  controller of the sweep must have it);
* ``reference.*``: a scalar field of :class:`jaxforce.Reference`;
* ``x0``: the initial position, m; ``seed``: the noise seed (grid only);
* derived axes (:data:`DERIVED`), which set several fields at once:
  ``membrane.a_hc`` (``gamma = 1.5 a_hc lambda``), ``membrane.thickness``
  (multiplies ``lambda`` and ``gamma``), ``plant.friction.level`` (multiplies
  ``F_c`` and ``F_s``), ``params.b_nominal`` (the nominal ``b`` of whichever
  controller runs: ``b_hat`` or ``b_n``).

The names a user may type for convenience (:data:`ALIASES`) are replaced by
their path once, when an axis is built; nothing downstream sees an alias.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple, Sequence

import numpy as np

from ..paths import get_path, leaf_paths, resolve_path, set_paths
from ..validation import ParameterError, _fmt, check_range
from ..world.contact import gamma_from_a_hc

#: Documented shorthand -> path prefix (docs/sweeps.md, "Parameters").
ALIASES = {
    "membrane.lambda": "membrane.lam",
    "freq": "reference.freq",
    "ctrl.": "params.",
    "drive.": "plant.drive.",
    "friction.": "plant.friction.",
}
#: Derived axes, in the order they are applied (after every direct field).
DERIVED = ("membrane.a_hc", "membrane.thickness", "plant.friction.level", "params.b_nominal")
#: Fields that hold a controller's nominal ``b`` (model mismatch), in the order they are looked for.
NOMINAL_B_FIELDS = ("b_hat", "b_n")
#: Physical limits of swept values beyond the objects' own checks, ``path: (lo, hi, lo_open)``:
#: Hunt-Crossley needs ``nu > 1`` (docs/model.md, section 4; ``nu <= 1`` gives an infinite
#: stiffness at first contact), ``a_hc >= 0`` (no negative damping).
PHYSICAL_LIMITS = {
    "membrane.nu": (1.0, 5.0, True),
    "membrane.lam": (0.0, math.inf, True),
    "membrane.gamma": (0.0, math.inf, False),
    "membrane.a_hc": (0.0, math.inf, False),
    "membrane.thickness": (0.0, math.inf, True),
    "plant.friction.level": (0.0, math.inf, False),
    "x0": (-1.0, 1.0, False),
}


def canonical(name: str) -> str:
    """The path a user's name stands for (the documented :data:`ALIASES` replaced)."""
    n = str(name).strip()
    for short, full in ALIASES.items():
        if n == short or (short.endswith(".") and n.startswith(short)):
            return full + n[len(short):]
    return n


class Target(NamedTuple):
    """Where a design column goes.

    Attributes:
      name: the column's path (``membrane.nu``, ``params.gains.mu``).
      tree: ``world``, ``params``, ``reference``, ``derived``, ``x0`` or ``seed``.
      path: the path inside that tree (``nu`` is ``membrane.nu`` in the world).
    """

    name: str
    tree: str
    path: str


def nominal_b_field(params: Any, ctrl_name: str = "") -> str:
    """The field of ``params`` that holds the nominal ``b``."""
    for f in NOMINAL_B_FIELDS:
        if f in leaf_paths(params):
            return f
    raise ParameterError(
        f"sweep over 'params.b_nominal': controller {ctrl_name!r} has no nominal b (none of {list(NOMINAL_B_FIELDS)}; "
        f"a model-free law?); its fields: {sorted(leaf_paths(params, scalars_only=True))}"
    )


def sweepable(params: Any = None) -> list[str]:
    """Every path a sweep accepts (world, derived, reference, and ``params.*`` of ``params``)."""
    from ..reference import Reference
    from ..world.presets import World

    names = list(leaf_paths(World(), scalars_only=True)) + list(DERIVED[:3])
    names += list(leaf_paths(Reference(), "reference.", scalars_only=True))
    if params is not None:
        names += list(leaf_paths(params, "params.", scalars_only=True))
        if any(f in leaf_paths(params) for f in NOMINAL_B_FIELDS):
            names.append("params.b_nominal")
    return names + ["x0", "seed"]


def resolve(name: str, world: Any, reference: Any, params_by_ctrl: dict[str, Any]) -> Target:
    """The :class:`Target` of a canonical path, checked against the base world, reference and every controller.

    Raises:
      ParameterError: unknown path, a structure or array field, or a
        controller parameter that one of the sweep's controllers does not have.
    """
    if name in ("seed", "x0"):
        return Target(name, name, "")
    if name == "params.b_nominal":
        for ctrl_name, params in params_by_ctrl.items():
            nominal_b_field(params, ctrl_name)
        return Target(name, "derived", "")
    if name in DERIVED:
        return Target(name, "derived", "")
    head, _, rest = name.partition(".")
    if head == "params" and rest:
        for ctrl_name, params in params_by_ctrl.items():
            try:
                resolve_path(params, rest, where="sweep", short=False, scalar=True)
            except ParameterError as exc:
                raise ParameterError(f"sweep over {name!r}: controller {ctrl_name!r} cannot take it: {exc}") from None
        return Target(name, "params", rest)
    if head == "reference" and rest:
        return Target(name, "reference", resolve_path(reference, rest, where="sweep", short=False, scalar=True))
    if head in {f.name for f in dataclasses.fields(world)}:
        return Target(name, "world", resolve_path(world, name, where="sweep", short=False, scalar=True))
    raise ParameterError(
        f"sweep: unknown parameter {name!r}; paths start with plant., membrane., sensors., reference., "
        f"params. (controller), or are one of {list(DERIVED) + ['x0', 'seed']} (`jaxforce sweep --list-params`)"
    )


def check_range_limits(ranges: Sequence[Any]) -> None:
    """Refuse a sampled range (:class:`~jaxforce.sweep.design.Range`) that reaches outside
    :data:`PHYSICAL_LIMITS`, ends included, whatever a draw from it would hit."""
    for r in ranges:
        if r.name in PHYSICAL_LIMITS:
            lo, hi, lo_open = PHYSICAL_LIMITS[r.name]
            if r.lo < lo or (lo_open and r.lo == lo) or r.hi > hi:
                raise ParameterError(f"sweep: range {r.name} = {r.lo:g}:{r.hi:g} reaches outside the physical range "
                                     f"{_fmt(lo, hi, lo_open, False)}")


def check_limits(targets: Sequence[Target], values: np.ndarray) -> None:
    """Refuse a column with values outside :data:`PHYSICAL_LIMITS` (one line: path, value, allowed range)."""
    for j, t in enumerate(targets):
        if t.name in PHYSICAL_LIMITS and values.shape[0]:
            lo, hi, lo_open = PHYSICAL_LIMITS[t.name]
            check_range("sweep", t.name, values[:, j], lo, hi, lo_open=lo_open)


def apply_point(targets: Sequence[Target], row: Any, world: Any, params: Any, reference: Any, x0: Any):
    """``(world, params, reference, x0)`` with the point ``row`` (one value per target) applied.

    Works on concrete numbers (validation) and on tracers (inside ``vmap``).
    Direct fields are set first (one rebuild per tree), then the derived axes
    in the order of :data:`DERIVED`.
    """
    direct: dict[str, dict[str, Any]] = {"world": {}, "params": {}, "reference": {}}
    derived: dict[str, Any] = {}
    for t, v in zip(targets, row):
        if t.tree in direct:
            direct[t.tree][t.path] = v
        elif t.tree == "derived":
            derived[t.name] = v
        elif t.tree == "x0":
            x0 = v
    world = set_paths(world, direct["world"])
    params = set_paths(params, direct["params"])
    reference = set_paths(reference, direct["reference"])
    for name in (n for n in DERIVED if n in derived):
        v, mem, fr = derived[name], world.membrane, world.plant.friction
        if name == "membrane.a_hc":
            world = set_paths(world, {"membrane.gamma": gamma_from_a_hc(v, mem.lam)})
        elif name == "membrane.thickness":
            world = set_paths(world, {"membrane.lam": v * mem.lam, "membrane.gamma": v * mem.gamma})
        elif name == "plant.friction.level":
            world = set_paths(world, {"plant.friction.F_c": v * fr.F_c, "plant.friction.F_s": v * fr.F_s})
        elif name == "params.b_nominal":
            params = set_paths(params, {nominal_b_field(params): v})
    return world, params, reference, x0


def column(targets: Sequence[Target], values: np.ndarray, params: Any, path: str) -> np.ndarray:
    """Per point, the value of the controller parameter at ``path`` (swept, or the base value everywhere)."""
    for j, t in enumerate(targets):
        if t.tree == "params" and t.path == path:
            return values[:, j]
    return np.full(values.shape[0], float(np.asarray(get_path(params, path))))
