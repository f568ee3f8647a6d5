"""Ways of writing the loop so that XLA:CPU fuses it well; same values, less work.

:func:`sum_last` / :func:`dot_last`: sums over short trailing axes written as
explicit additions. In one large vmapped batch XLA:CPU hands a reduction
(``jnp.sum``, a vector ``@``) to a library kernel (YNNPACK) that costs several
times the plain elementwise loop when the reduced axis is short; a chain of
additions over slices fuses into the surrounding elementwise kernel instead
(docs/performance.md, item 5). But it fuses into *every* kernel that needs the
sum: where several do, :func:`dot_stored` is the better form.

:func:`computed_once` and :func:`dot_stored`: a value that many kernels need, computed once.

:func:`runs_minor`: a layout hint for the batched carry of the simulation loop.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array
from jax.experimental.layout import Layout, with_layout_constraint


@jax.custom_jvp
def sum_last(x: Array) -> Array:
    """``x.sum(-1)`` as a left-to-right chain of additions (the order of a plain loop), shape ``x.shape[:-1]``.

    For short axes only (the chain is unrolled in the traced program). The
    derivative is the ordinary ``jnp.sum``: differentiating the chain itself
    would transpose each slice into a padded full-size array (quadratic work
    in the backward pass), whereas the transpose of a sum is a broadcast.
    """
    n = x.shape[-1]
    if n == 0:
        return x.sum(-1)
    out = x[..., 0]
    for i in range(1, n):
        out = out + x[..., i]
    return out


@sum_last.defjvp
def _sum_last_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    return sum_last(x), jnp.sum(t, axis=-1)


def dot_last(a: Array, b: Array) -> Array:
    """``(a * b).sum(-1)`` with :func:`sum_last`: an inner product over a short trailing axis."""
    return sum_last(a * b)


def dot_stored(a: Array, b: Array) -> Array:
    """``(a * b).sum(-1)`` as one reduction, which XLA:CPU computes in a kernel of its own and stores.

    For a sum that several kernels of a step need: XLA:CPU never fuses a
    reduction into an elementwise consumer, so its result is computed once and
    read by every consumer. Written as an unrolled chain (:func:`dot_last`) it
    is cheap elementwise code, and XLA duplicates it into each consumer: the
    RBF output ``u_NN = w . phi`` (28 terms) is part of ``u``, which ~7 carried
    outputs of a step need (the delay line, the effort and total-variation
    sums, the status test), so every control step summed the 28 products ~7
    times, in a sweep group reading them as stride-28 columns of the
    ``(32, 28)`` batch. Same-process A/B, groups of 32, swept ``nu``, with
    the reference change of the same commit: 1.13-1.17x float64, 1.35-1.5x
    float32 per run-step (docs/performance.md, item 13). In one plain vmap of
    thousands of runs XLA hands the reduction to its YNNPACK kernel instead,
    which the ablation measured at 1-9 % slower than the chain; a sweep on CPU
    uses that path only with fewer host devices than cores.
    """
    return jnp.sum(a * b, axis=-1)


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
