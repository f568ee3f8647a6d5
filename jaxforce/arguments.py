"""Argument checks of the public entry points (:func:`jaxforce.simulate`, :func:`jaxforce.stability_report`).

Python types and static shapes only, never values that may be traced, so that a bad call is one
:class:`jaxforce.ParameterError` before anything compiles, naming the argument, what it got and what is
allowed, and a good one composes with ``jit``, ``vmap`` and ``grad`` exactly as before.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .controllers.base import check_params_type
from .paths import leaf_paths
from .units import quantity
from .validation import ParameterError
from .world.presets import World

Array = jax.Array


NUMERIC = (int, float, np.ndarray, np.generic, jax.Array)
"""What a leaf JAX can trace may be (tracers are ``jax.Array``s)."""


def describe(value: Any) -> str:
    """A short description of ``value`` for an error message: ``the str 'proposed'``, ``a float64 array of
    shape (3,)``, ``a traced int64[] (under jit/vmap/grad)``, ``a dict``."""
    if isinstance(value, jax.core.Tracer):
        return f"a traced {value.dtype}{list(value.shape)} (under jit/vmap/grad)"
    if isinstance(value, (str, bool, int, float)):
        return f"the {type(value).__name__} {value!r}"
    if value is None:
        return "None"
    if hasattr(value, "shape") and hasattr(value, "dtype"):
        return f"a {value.dtype} array of shape {tuple(value.shape)}"
    return f"a {type(value).__name__}"


def refuse(where: str, name: str, value: Any, allowed: str) -> ParameterError:
    """The error ``<where>: <name>: got <what>; allowed: <allowed>`` (:func:`describe` says what)."""
    return ParameterError(f"{where}: {name}: got {describe(value)}; allowed: {allowed}")


def check_controller(controller: Any, where: str) -> None:
    """Raise :class:`ParameterError` unless ``controller`` implements the Controller protocol and is hashable."""
    example = f"jaxforce.controller({controller if isinstance(controller, str) else 'proposed'!r})"
    if isinstance(controller, str) or not all(callable(getattr(controller, m, None))
                                              for m in ("default_params", "init", "step")):
        raise refuse(where, "controller", controller, f"a Controller object, e.g. {example}")
    try:
        hash(controller)
    except TypeError:
        raise refuse(where, "controller", controller, "a hashable Controller (a frozen dataclass: it is a static "
                      "argument of the jitted loop)") from None


def check_params(controller: Any, params: Any, where: str) -> None:
    """Raise :class:`ParameterError` unless ``params`` is the controller's kind of tree with leaves of its shapes."""
    check_params_type(controller, params, where)
    if dataclasses.is_dataclass(params):
        _check_leaves(params, controller, "params", where)


def check_world(world: Any, where: str) -> None:
    """Raise :class:`ParameterError` unless ``world`` is a :class:`World` whose leaves have the default's shapes."""
    if not isinstance(world, World):
        raise refuse(where, "world", world, "a jaxforce.World, e.g. jaxforce.world('default')")
    _check_leaves(world, World, "world", where)


@functools.lru_cache(maxsize=64)
def _default_shapes(make: Any) -> dict[str, tuple]:
    """``{path: shape}`` of the leaves of ``make()`` (a class) or ``make.default_params()`` (a controller)."""
    tree = make() if isinstance(make, type) else make.default_params()
    return {path: np.shape(v) for path, v in leaf_paths(tree).items()}


def _check_leaves(tree: Any, owner: Any, name: str, where: str) -> None:
    """Every leaf of ``tree`` is a number or array of the shape its owner takes.

    That shape is the parameter registry's (:mod:`jaxforce.units`, where sizes such as the number of RBF
    centres ``n`` may vary but must agree across the tree), else the default's (``owner``: the controller,
    or the class of ``tree``; for a leaf the registry does not know: the default's number of dimensions).
    Only static shapes are read, so traced leaves (``vmap``, ``grad``) pass as their concrete values
    would (about 0.2 ms per call for the proposed controller's tree and a world).
    """
    defaults = _default_shapes(owner)
    sizes: dict[str, tuple[int, str]] = {}
    for path, value in leaf_paths(tree).items():
        if not isinstance(value, NUMERIC):
            raise refuse(where, f"{name}.{path}", value, "a number or an array")
        got, q = np.shape(value), quantity(tree, path)
        if q is None:  # not in the registry (a user's controller): the default's number of dimensions
            want = defaults.get(path)
            if want is not None and len(got) != len(want):
                allowed = f"a {len(want)}-d array like the default's {want}" if want else "a scalar, shape ()"
                raise ParameterError(f"{where}: {name}.{path}: got shape {got}; allowed: {allowed}")
            continue
        fixed = [sizes[d][0] if isinstance(d, str) and d in sizes else d for d in q.shape]
        if len(got) != len(q.shape) or any(isinstance(w, int) and g != w for g, w in zip(got, fixed)):
            text = "(" + ", ".join(map(str, fixed)) + ("," if len(fixed) == 1 else "") + ")"
            known = [f"{d} = {sizes[d][0]} from {name}.{sizes[d][1]}" for d in q.shape if d in sizes]
            raise ParameterError(f"{where}: {name}.{path}: got shape {got}; allowed: shape {text}"
                                 + (f" ({', '.join(known)})" if known else ""))
        for d, g in zip(q.shape, got):
            if isinstance(d, str):
                sizes.setdefault(d, (g, path))


def static_count(where: str, name: str, value: Any) -> None:
    """A step count that fixes the scan's length: refuse a traced one with the reason."""
    if isinstance(value, jax.core.Tracer):
        raise refuse(where, name, value, "a static Python int (it fixes the scan length): compute it outside "
                      "jit, or mark the argument static (jax.jit(..., static_argnames=...))")


@functools.lru_cache(maxsize=None)
def _raw_key_shape(impl: str) -> tuple:
    """Shape of a raw ``jax.random.PRNGKey`` under the PRNG implementation ``impl`` ((2,) for threefry;
    ``impl``, the configured one, is only the cache key)."""
    return jax.eval_shape(jax.random.PRNGKey, 0).shape


def key_of(key: Any) -> Array:
    """The PRNG key for the sensor noise: ``key`` itself, or ``jax.random.PRNGKey(key)`` for an integer seed."""
    if key is None:
        return jax.random.PRNGKey(0)
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        return jax.random.PRNGKey(key)
    dtype, shape = getattr(key, "dtype", None), getattr(key, "shape", None)  # static, also when traced
    if dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key) and shape == ():
        return key  # a typed key, jax.random.key(seed)
    if dtype is not None and shape == () and jnp.issubdtype(dtype, jnp.integer):
        return jax.random.PRNGKey(key)  # an integer seed as a 0-d array (it may be traced: vmap over seeds)
    if dtype == jnp.uint32 and tuple(shape) == _raw_key_shape(jax.config.jax_default_prng_impl):
        return key  # a raw key, jax.random.PRNGKey(seed)
    raise refuse("simulate", "key", key, "a PRNG key (jax.random.PRNGKey(seed) or jax.random.key(seed)) or an "
                  "integer seed")
