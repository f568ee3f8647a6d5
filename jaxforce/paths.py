"""Dotted paths into parameter pytrees: list, read, set, resolve.

A path names a leaf of a tree of :func:`jaxforce._pytree.pytree` dataclasses
by its field names, ``"gains.mu"`` in a controller's parameters or
``"membrane.nu"`` in a :class:`jaxforce.World`. Static fields (structure under
``jit``) are not leaves. These are the only path helpers of the package: the
sweep (which world field or controller gain a design column sets) and the
tuner (which gains it tunes) both use them.

Every function is pure; :func:`set_paths` returns a new tree and works on
tracers (inside ``jit``/``vmap``/``grad``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

from .validation import ParameterError


def _is_node(obj: Any) -> bool:
    return dataclasses.is_dataclass(obj) and not isinstance(obj, type)


def leaf_paths(tree: Any, prefix: str = "", *, scalars_only: bool = False) -> dict[str, Any]:
    """Every data leaf of ``tree`` by dotted path, in field order (static fields skipped).

    Args:
      tree: a pytree dataclass.
      prefix: prepended to every path (e.g. ``"params."``).
      scalars_only: keep only 0-d leaves (array leaves such as RBF centres dropped).

    Returns:
      ``{path: value}``.
    """
    out: dict[str, Any] = {}
    for f in dataclasses.fields(tree):
        if f.metadata.get("static"):
            continue
        v = getattr(tree, f.name)
        path = prefix + f.name
        if _is_node(v):
            out.update(leaf_paths(v, path + ".", scalars_only=scalars_only))
        elif not scalars_only or np.ndim(v) == 0:
            out[path] = v
    return out


def get_path(tree: Any, path: str) -> Any:
    """The value at ``path`` (a leaf or a sub-tree); ParameterError if a part is missing."""
    obj = tree
    for part in path.split("."):
        if not _is_node(obj) or part not in {f.name for f in dataclasses.fields(obj)}:
            raise ParameterError(f"{path!r} is not a path of {type(tree).__name__}; allowed: {sorted(leaf_paths(tree))}")
        obj = getattr(obj, part)
    return obj


def set_paths(tree: Any, values: Mapping[str, Any]) -> Any:
    """A copy of ``tree`` with the leaves at the given dotted paths replaced.

    Each sub-tree is rebuilt once whatever the number of paths under it
    (``dataclasses.replace``, so construction-time range checks run on concrete
    values and are skipped for tracers).
    """
    if not values:
        return tree
    nested: dict[str, dict[str, Any]] = {}
    for path, v in values.items():
        head, _, rest = path.partition(".")
        nested.setdefault(head, {})[rest] = v
    kw = {}
    for head, sub in nested.items():
        kw[head] = sub[""] if "" in sub else set_paths(getattr(tree, head), sub)
    return dataclasses.replace(tree, **kw)


def resolve_path(tree: Any, name: str, *, where: str = "", short: bool = True, scalar: bool = False) -> str:
    """The full dotted path of a leaf named by a user.

    Args:
      tree: the pytree dataclass ``name`` refers to.
      name: a full path, or (``short``) a path suffix that is unique, e.g.
        ``"kappa"`` for ``"rbf.kappa"``.
      where: prefix of error messages (``"tune"``, ``"sweep"``).
      short: accept unique suffixes.
      scalar: refuse array-valued leaves.

    Raises:
      ParameterError: one line naming ``name`` and why it is refused: an
        unknown field (with the allowed paths), an ambiguous suffix, a static
        (structure) field, a group rather than a leaf, or an array where a
        scalar is needed.
    """
    pre = f"{where}: " if where else ""
    kind = type(tree).__name__
    paths = leaf_paths(tree)
    if name in paths:
        if scalar and np.ndim(paths[name]) != 0:
            raise ParameterError(f"{pre}{name!r} is an array of shape {np.shape(paths[name])}; "
                                 f"only scalar fields are allowed here")
        return name
    if short:
        hits = [p for p in paths if p.endswith("." + name)]
        if len(hits) == 1:
            return resolve_path(tree, hits[0], where=where, short=False, scalar=scalar)
        if len(hits) > 1:
            raise ParameterError(f"{pre}parameter {name!r} is ambiguous in {kind}: {sorted(hits)}; give the full path")
    # Say precisely why the path is not a leaf.
    obj, parts = tree, name.split(".")
    for i, part in enumerate(parts):
        if not _is_node(obj):
            raise ParameterError(f"{pre}{name!r}: {'.'.join(parts[:i])!r} is a value, not a group")
        fields = {f.name: f for f in dataclasses.fields(obj)}
        if part not in fields:
            allowed = sorted(leaf_paths(tree, scalars_only=scalar))
            raise ParameterError(f"{pre}unknown parameter {name!r}: {type(obj).__name__} has no field {part!r}; "
                                 f"allowed: {allowed}")
        if fields[part].metadata.get("static"):
            raise ParameterError(f"{pre}{name!r} is structure (static under jit), not a value; "
                                 "set it when building the object")
        obj = getattr(obj, part)
    raise ParameterError(f"{pre}{name!r} is a group of parameters; name one of its fields: "
                         f"{sorted(leaf_paths(obj, name + '.'))}")
