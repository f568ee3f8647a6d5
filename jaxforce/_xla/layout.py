"""Layout hints for the batched closed loop (applied through :mod:`jaxforce._xla.hints`); same values, less work.

:func:`computed_once`: a value that many kernels need, computed once and stored.

:func:`runs_minor`: a layout hint for the batched carry of the simulation loop.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array
from jax.experimental.layout import Layout, with_layout_constraint


def computed_once(pred: Array) -> Array:
    """``pred`` (boolean), marked so that XLA:CPU computes it in one kernel and stores it.

    XLA:CPU has no multi-output fusion: every output of a step is its own
    kernel, and a cheap value that several outputs need is recomputed inside
    each of them, together with everything it depends on. The simulation's
    per-run "keep this step" predicate depends on every new state value (it
    tests them for finiteness), so each of the ~20 carried outputs, and each
    of the 28 RBF weights, recomputed the whole controller step to get it.
    XLA does not duplicate operations it classes as expensive, such as
    ``sqrt``, into several consumers; passing the predicate through one (exact:
    ``sqrt(0) = 0``, ``sqrt(1) = 1``) makes it a stored value. A hint about
    speed only: the result is ``pred`` whatever the compiler does with it.
    Same-process A/B: 1.14x less CPU time per batched run-step.
    """
    f = jax.lax.stop_gradient(pred.astype(jnp.result_type(float)))
    return jnp.sqrt(f) > 0.5


MAX_GROUP = 32
"""Largest vmapped group for which the batch runner switches the loop hints on: in one vmap of 4096
runs a runs-minor carry was 6-17 % slower (docs/performance.md)."""


def _runs_minor_rule(axis_size: int, in_batched, x: Array):
    (batched,) = in_batched
    if batched and x.ndim >= 2:
        x = with_layout_constraint(x, Layout(tuple(range(1, x.ndim)) + (0,)))
    return x, batched


@jax.custom_jvp
def runs_minor(x: Array) -> Array:
    """``x``, with a layout hint: under ``vmap`` of at most :data:`RUNS_MINOR_MAX` runs, XLA stores it
    with the run axis minor-most (``(runs, n)`` as ``n`` rows of ``runs``).

    For the simulation's carried state. vmap puts the run axis first, and
    XLA:CPU keeps a loop's carried ``(runs, n)`` arrays row-major: each run's
    ``n`` values together. The RBF step works on ``(n, runs)`` arrays (runs on
    the minor axis, :func:`jaxforce.controllers.rbfnn.step`), so the kernels
    of a step that read the 28 carried weights (the output ``u_NN``, the
    learning law, the finiteness test, the status select) transposed them on
    the way in and out. With the hint the carry is stored runs-minor and those
    reads follow the RBF step's layout. A layout is not a value: results are
    bit for bit those without the hint. Same-process A/B in sweep groups of 32
    runs, every metric returned: 1.05-1.07x per run-step in float64 with a swept
    ``nu`` (medians of three runs), within noise with ``nu`` fixed; 1.06-1.08x
    in float32. In one vmap of 4096 runs a runs-minor carry was 6-17 %
    *slower*, hence the limit: the sweep runner's CPU group size
    (docs/performance.md, item 15).
    The simulation's finiteness test of the new state reads its leaves through
    it too (item 16): otherwise XLA transposed the freshly computed weights
    back to ``(runs, 28)`` for the test, recomputing the learning law inside
    it; with the hint they are stored once, runs-minor, and the test reads
    them (1.02-1.12x, most in float32).
    Unbatched, for larger batches and for per-run scalars it is the identity;
    its derivative is the identity.
    """
    f = jax.custom_batching.custom_vmap(lambda y: y)
    f.def_vmap(_runs_minor_rule)
    return f(x)


@runs_minor.defjvp
def _runs_minor_jvp(primals, tangents):
    return runs_minor(primals[0]), tangents[0]
