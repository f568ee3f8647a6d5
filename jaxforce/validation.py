"""Python-time parameter checks (diffrax ``__check_init__`` style).

Checks run when a parameter object is built from concrete numbers. Inside
``jit``/``vmap``/``grad`` the leaves are tracers and the checks are skipped:
they already ran when the user built the concrete object. :class:`Parser` is
the command-line side of the same rule: a usage error is one line, exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any, Iterable

import jax
import numpy as np


class ParameterError(ValueError):
    """A parameter is outside its allowed range, non-finite or unknown."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line (``PROG: error: ...``), exit code 2: the
    ``jaxforce`` CLI's and every ``python -m`` tool's."""

    def error(self, message: str):  # noqa: D401 - argparse's API
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def _get_value(self, action, arg_string):  # argparse's hook for every option value
        # no option of these tools takes an empty value: `--out ""` is not the current folder, nor
        # `--params ""` the defaults, nor `--controllers ""` every controller
        if action.option_strings and not arg_string.strip():
            raise argparse.ArgumentError(action, f"an empty value {arg_string!r}; give a value")
        return super()._get_value(action, arg_string)


def _concrete(value: Any) -> np.ndarray | None:
    if isinstance(value, (bool, int, float, np.number, np.ndarray)):
        return np.asarray(value, dtype=float)
    if isinstance(value, jax.Array) and not isinstance(value, jax.core.Tracer):
        try:
            return np.asarray(value, dtype=float)
        except Exception:  # pragma: no cover - e.g. deleted buffers
            return None
    return None


def _fmt(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    left = "(" if lo_open or math.isinf(lo) else "["
    right = ")" if hi_open or math.isinf(hi) else "]"
    return f"{left}{lo:g}, {hi:g}{right}"


def check_range(
    where: str,
    name: str,
    value: Any,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
) -> None:
    """Raise :class:`ParameterError` unless every element of ``value`` is finite and in range.

    Args:
      where: the owning object, e.g. ``"Plant"``.
      name: the field name.
      value: a number or array; tracers and non-numeric leaves are skipped.
      lo, hi: bounds; ``lo_open``/``hi_open`` make them strict.
    """
    arr = _concrete(value)
    if arr is None:
        return
    allowed = _fmt(lo, hi, lo_open, hi_open)
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{where}.{name} = {value!r} is not finite; allowed range {allowed}")
    bad = (arr < lo) | (arr > hi)
    if lo_open:
        bad |= arr == lo
    if hi_open:
        bad |= arr == hi
    if np.any(bad):
        shown = arr[bad].ravel()[0] if arr.ndim else float(arr)
        raise ParameterError(f"{where}.{name} = {shown:g} is outside the allowed range {allowed}")


def check_choice(where: str, name: str, value: Any, choices: tuple[str, ...] | list[str]) -> None:
    """Raise :class:`ParameterError` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ParameterError(f"{where}.{name} = {value!r} is not one of {sorted(choices)}")


def check_list(where: str, name: str, value: Any) -> None:
    """Raise :class:`ParameterError` unless ``value`` is a list or tuple: a config string where a list goes
    (``controllers = "proposed"``) would otherwise be read character by character."""
    if not isinstance(value, (list, tuple)):
        kind = "a string" if isinstance(value, str) else f"a {type(value).__name__}"
        raise ParameterError(f"{where}.{name} = {value!r} must be a list: it is {kind}; allowed: a list (a TOML "
                             f"array), e.g. [{value!r}]")


def repeated(values) -> list:
    """The items that ``values`` holds more than once, each once, in order of their second appearance.
    The one test for a name given twice; :func:`check_distinct` and the callers that word their own
    message (a sweep axis, a compared method, a certified file) use it."""
    seen, twice = set(), []
    for v in values:
        if v in seen and v not in twice:
            twice.append(v)
        seen.add(v)
    return twice


def check_distinct(label: str, values) -> None:
    """Raise :class:`ParameterError` when ``values`` (a repeatable flag's, e.g. ``--controller``) holds an
    item twice: it would be computed twice, or silently once."""
    twice = repeated(values)
    if twice:
        raise ParameterError(f"{label} = {list(values)!r} names {', '.join(map(repr, twice))} more than once; "
                             "allowed: each once")


def check_int(where: str, name: str, value: Any, lo: int, hi: int | None = None) -> None:
    """Raise :class:`ParameterError` unless ``value`` is an integer in ``[lo, hi]``."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
        raise ParameterError(f"{where}.{name} = {value!r} must be an integer >= {lo}")
    if value < lo or (hi is not None and value > hi):
        rng = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ParameterError(f"{where}.{name} = {value} is outside the allowed range {rng}")


def _parse_bool(text: str) -> bool:
    """``true`` / ``false`` (any case) -> bool; anything else is a ``ValueError``."""
    word = text.strip().lower()
    if word not in ("true", "false"):
        raise ValueError(text)
    return word == "true"


def field_overrides(items: Iterable[str], cls: type, where: str) -> dict[str, Any]:
    """``["name=value", ...]`` (repeatable ``KEY=VALUE`` CLI flags) -> ``{name: value}`` for the fields of
    dataclass ``cls`` that hold a number, a string or a boolean (``true``/``false``): those whose default
    is one, and those annotated ``int | None`` (``float``, ``str``, ``bool`` alike), whose value
    ``none`` unsets them (``smoothing_start=0.3``, ``smoothing_start=none``). Each value is converted to
    the field's type.

    Range checks are left to ``cls`` itself. Raises :class:`ParameterError` (one line naming ``where``,
    the item and the allowed keys or type) on a malformed item, an unknown key or a value of the wrong type.
    """
    kinds = dict(_scalar_fields(cls))
    out: dict[str, Any] = {}
    for item in items:
        key, sep, val = str(item).partition("=")
        key = key.strip()
        if not sep or key not in kinds:
            raise ParameterError(f"{where} {item!r}: expected KEY=VALUE with KEY one of {list(kinds)}")
        kind, optional = kinds[key]
        if optional and val.strip().lower() == "none":
            out[key] = None
            continue
        try:
            out[key] = _parse_bool(val) if kind is bool else kind(val.strip())
        except ValueError:
            what = "bool (true or false)" if kind is bool else kind.__name__
            raise ParameterError(f"{where} {key} = {val!r} is not a {what}" + (" or none" if optional else "")) from None
    return out


SCALARS = {t.__name__: t for t in (int, float, str, bool)}
"""The scalar types a dataclass field of a config may be annotated with, by name."""


def scalar_annotation(annotation: Any) -> tuple[type | None, bool]:
    """``(type, optional)`` of a field annotation: ``float`` -> ``(float, False)``, ``"int | None"`` ->
    ``(int, True)`` (the text of ``from __future__ import annotations`` or a type); ``(None, optional)``
    for any other annotation (a tuple, a dict, ``Any``)."""
    ann = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", str(annotation))
    ann = ann.replace(" ", "")
    optional = ann.endswith("|None")
    return SCALARS.get(ann.removesuffix("|None")), optional


def _scalar_fields(cls: type):
    """``(name, (type, optional))`` of the scalar fields of dataclass ``cls`` (see :func:`field_overrides`)."""
    for f in dataclasses.fields(cls):
        kind, optional = scalar_annotation(f.type)
        if type(f.default) in (int, float, str, bool):
            yield f.name, (type(f.default), False)
        elif f.default is None and optional and kind is not None:
            yield f.name, (kind, True)


def guarded(prog: str, body) -> int:
    """``body()``'s exit code, with the CLI's contract for the failures every command shares: bad input
    (:class:`jaxforce.ParameterError`) is one line ``<prog>: error: ...`` on stderr and code 2, Ctrl-C is
    code 130. Every entry point (``jaxforce <command>``, ``python -m tuning.compare``, ...) runs through it."""
    import sys

    try:
        return int(body() or 0)
    except ParameterError as exc:
        message = " ".join(str(exc).split())  # always one line
        print(f"{prog}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
