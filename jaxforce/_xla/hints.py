"""The one switch for the closed loop's XLA:CPU layout hints.

The model files (``world/``, ``controllers/``, ``simulate.py``) are written
as the paper's equations. Three hints about *where XLA stores values* (never
what they are: results are bit for bit the same with or without them) help
XLA:CPU when a sweep runs the loop in vmapped groups of a few dozen runs
(``jaxforce.batch``); they are the identity unless switched on:

* ``carry``: the scan's carried state stored with the run axis minor-most
  (:func:`jaxforce._xla.layout.runs_minor`), so that the per-step kernels read
  the ``(runs, 28)`` RBF weights as contiguous rows of runs;
* ``leaf``: the same for each leaf tested by the per-run finiteness check;
* ``stored``: the per-run "keep this step" predicate computed once and stored
  (:func:`jaxforce._xla.layout.computed_once`) instead of being recomputed in
  each of the ~20 kernels of the carried outputs.

The batch runner switches them on (``jaxforce.batch.vmap_runs(..., hints=...)``)
for CPU groups of at most :data:`jaxforce._xla.layout.MAX_GROUP` runs;
``JAXFORCE_XLA_HINTS=0`` in the environment turns them off everywhere (for
ablations and bisecting). The measured gain of each is in docs/performance.md.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from typing import Any, Callable, NamedTuple

import jax

from .layout import computed_once, runs_minor

_ACTIVE: contextvars.ContextVar[bool] = contextvars.ContextVar("jaxforce_xla_hints", default=False)


def allowed() -> bool:
    """False when ``JAXFORCE_XLA_HINTS=0`` is set (then :func:`enabled` switches nothing on)."""
    return os.environ.get("JAXFORCE_XLA_HINTS", "1") != "0"


@contextlib.contextmanager
def enabled(on: bool = True):
    """Within this block, simulations traced without an explicit ``hints=`` use the loop hints."""
    tok = _ACTIVE.set(bool(on) and allowed())
    try:
        yield
    finally:
        _ACTIVE.reset(tok)


def active() -> bool:
    """Whether the loop hints are switched on in the current context."""
    return _ACTIVE.get()


def _identity(x):
    return x


class LoopHints(NamedTuple):
    """The hints the closed loop applies (identities when off)."""

    carry: Callable[[Any], Any]
    leaf: Callable[[Any], Any]
    stored: Callable[[Any], Any]


_OFF = LoopHints(_identity, _identity, _identity)
_ON = LoopHints(lambda tree: jax.tree_util.tree_map(runs_minor, tree), runs_minor, computed_once)


def loop_hints(on: bool) -> LoopHints:
    """The hints for a loop traced with the switch ``on`` (a static argument of the jitted loop)."""
    return _ON if on else _OFF
