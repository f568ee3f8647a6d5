"""Small helpers for parameter and state pytrees.

Parameters are frozen dataclasses registered with
:func:`jax.tree_util.register_dataclass`: array-valued fields are pytree leaves
(traced, so ``vmap`` and ``grad`` reach them), fields marked with
:func:`static_field` are structure (part of the treedef, hashed by ``jit``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")


def pytree(cls: type[T]) -> type[T]:
    """Turn ``cls`` into a frozen dataclass registered as a JAX pytree.

    ``__post_init__`` checks run when a user builds an object, not when JAX
    rebuilds one from leaves (unflattening bypasses ``__init__``, as equinox
    does), so gradient and optimiser-update trees with the same structure
    never trip range checks.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    cls.replace = lambda self, **kw: dataclasses.replace(self, **kw)  # type: ignore[attr-defined]
    fields = dataclasses.fields(cls)
    data = tuple(f.name for f in fields if not f.metadata.get("static", False))
    meta = tuple(f.name for f in fields if f.metadata.get("static", False))

    def flatten_with_keys(obj):
        return [(jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in data], tuple(getattr(obj, n) for n in meta)

    def flatten(obj):
        return [getattr(obj, n) for n in data], tuple(getattr(obj, n) for n in meta)

    def unflatten(aux, children):
        obj = object.__new__(cls)
        for n, v in zip(data, children):
            object.__setattr__(obj, n, v)
        for n, v in zip(meta, aux):
            object.__setattr__(obj, n, v)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


def strong_floats(tree: Any) -> Any:
    """``tree`` with its Python-float leaves made arrays of the default float dtype (other leaves as they are).

    ``jit`` traces a Python float as a *weakly typed* scalar and an array as a strongly typed one:
    two signatures, so parameters read from a file or a preset (floats) and the same parameters
    computed by a tuner (arrays) would each compile a program. Called at a compiled function's
    boundary, this gives both one signature. The values do not change, and neither does the
    arithmetic where the other operands have the default float dtype (float64 with
    ``jax_enable_x64``, else float32), as everywhere in a jaxforce run: only beside an array of a
    narrower float dtype would a weak float have been computed in that dtype instead.
    """
    import jax.numpy as jnp

    dtype = jnp.result_type(float)
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype=dtype) if type(v) is float else v, tree)


def static_field(default: Any = dataclasses.MISSING, **kw: Any) -> Any:
    """A dataclass field that is structure (static under ``jit``), not data."""
    return dataclasses.field(default=default, metadata={"static": True}, **kw)


def to_dict(tree: Any) -> Any:
    """Nested plain-Python view of a parameter pytree (for JSON/TOML output)."""
    import numpy as np

    if dataclasses.is_dataclass(tree) and not isinstance(tree, type):
        return {f.name: to_dict(getattr(tree, f.name)) for f in dataclasses.fields(tree)}
    if isinstance(tree, tuple) and hasattr(tree, "_fields"):
        return {k: to_dict(v) for k, v in zip(tree._fields, tree)}
    if isinstance(tree, (list, tuple)):
        return [to_dict(v) for v in tree]
    if isinstance(tree, (str, bool, int, float)) or tree is None:
        return tree
    arr = np.asarray(tree)
    return arr.item() if arr.ndim == 0 else arr.tolist()


def from_dict(cls: type[T], data: dict, *, where: str = "", complete: bool = False) -> T:
    """Build the dataclass ``cls`` from a nested dict, recursing into fields.

    Every value is checked against the class default before the object is
    built, so a bad file gives one :class:`~jaxforce.validation.ParameterError`
    naming the dotted field, the value and what is allowed, never a traceback:

    * unknown keys (naming the allowed ones);
    * a string, bool or table where a number goes, and a number where a string goes;
    * NaN or infinity anywhere (no parameter accepts them);
    * an array of another rank than the default (a list for a scalar, a matrix for a vector);
    * with ``complete=True``, a missing field (recursively): for files that
      describe an object in full, such as a membrane file, where a missing
      field is a mistake rather than "keep the default".

    Without ``complete``, missing keys keep the class defaults (a parameter
    file overrides a controller's defaults). Range checks are the class's own
    (``__post_init__``).
    """
    from .validation import ParameterError

    name = where or cls.__name__
    if not isinstance(data, dict):
        raise ParameterError(f"{name}: expected a table/mapping, got {type(data).__name__} {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ParameterError(f"{name}: unknown field(s) {unknown}; allowed: {sorted(fields)}")
    missing = [n for n in fields if n not in data]
    if complete and missing:
        raise ParameterError(f"{name}: missing required field(s) {missing}; a complete {cls.__name__} needs "
                             f"{sorted(fields)}")
    default = cls()
    kw = {}
    for key, value in data.items():
        current = getattr(default, key)
        path = f"{where}.{key}" if where else key
        if dataclasses.is_dataclass(current):
            kw[key] = from_dict(type(current), value, where=path, complete=complete)
        else:
            kw[key] = leaf_value(value, current, path)
    return cls(**kw)


def leaf_value(value: Any, default: Any, path: str) -> Any:
    """``value`` converted to the kind of ``default`` (number, array, string, bool, tuple), or a clear error.

    Raises:
      ParameterError: naming ``path``, the value and the expected kind.
    """
    import numpy as np

    from .validation import ParameterError

    def bad(expected: str):
        return ParameterError(f"{path} = {value!r} is not {expected}")

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise bad(f"a string (default {default!r})")
        return value
    if isinstance(default, tuple):  # static numeric tuple, e.g. a (lo, hi) range
        arr = _numbers(value, path, bad, "a list of numbers")
        if arr.shape != np.shape(default):
            raise ParameterError(f"{path} = {value!r} has shape {arr.shape}; expected {np.shape(default)}")
        return tuple(float(a) for a in arr)
    want = np.ndim(default)
    if want == 0:
        if isinstance(value, (list, dict, tuple)):
            raise bad("a number")
        arr = _numbers(value, path, bad, "a number")
        return int(value) if isinstance(default, int) and float(value).is_integer() else float(arr)
    arr = _numbers(value, path, bad, f"a {want}-dimensional list of numbers")
    if arr.ndim != want:
        raise ParameterError(f"{path} has shape {arr.shape}; expected a {want}-dimensional array like the default "
                             f"{np.shape(default)}")
    return arr


def _numbers(value: Any, path: str, bad, expected: str):
    import numpy as np

    from .validation import ParameterError

    def scalars(v):
        if isinstance(v, (list, tuple)):
            for x in v:
                yield from scalars(x)
        else:
            yield v

    for x in scalars(value):
        if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
            raise bad(expected)
    try:
        arr = np.asarray(value, dtype=float)
    except ValueError:  # ragged nested lists
        raise ParameterError(f"{path} = {value!r} is a ragged list; expected a rectangular array") from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{path} = {value!r} is not finite; allowed: finite numbers")
    return arr
