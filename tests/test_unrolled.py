"""jaxforce._unrolled: the ways of writing the loop for XLA:CPU give the plain values and derivatives."""

from __future__ import annotations

import re
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce._xla.layout import RUNS_MINOR_MAX, computed_once, dot_last, dot_stored, runs_minor, sum_last


def test_sums_and_predicate_equal_the_plain_forms():
    x = jnp.asarray(np.random.default_rng(0).normal(size=(5, 7)))
    y = jnp.asarray(np.random.default_rng(1).normal(size=(5, 7)))
    np.testing.assert_allclose(sum_last(x), x.sum(-1), rtol=1e-14)
    np.testing.assert_allclose(dot_last(x, y), (x * y).sum(-1), rtol=1e-13)
    np.testing.assert_allclose(dot_stored(x, y), (x * y).sum(-1), rtol=1e-13)
    np.testing.assert_allclose(jax.grad(lambda a: jnp.sum(sum_last(a) ** 2))(x), 2 * x.sum(-1, keepdims=True) + 0 * x)
    p = x > 0
    assert np.array_equal(computed_once(p), p) and np.array_equal(jax.vmap(computed_once)(p), p)


@pytest.mark.parametrize("runs", [1, 4, RUNS_MINOR_MAX, RUNS_MINOR_MAX + 1])
@pytest.mark.parametrize("shape", [(), (3,), (2, 3)])
def test_runs_minor_is_the_identity(runs, shape):
    x = jnp.asarray(np.random.default_rng(2).normal(size=(runs, *shape)))
    assert np.array_equal(runs_minor(x[0]), x[0])
    assert np.array_equal(jax.vmap(runs_minor)(x), x)  # eager
    assert np.array_equal(jax.jit(jax.vmap(runs_minor))(x), x)
    assert np.array_equal(jax.vmap(jax.vmap(runs_minor))(x[None]), x[None])  # nested vmap
    f = lambda a: jnp.sum(jnp.sin(jax.vmap(runs_minor)(a)))
    np.testing.assert_array_equal(jax.grad(f)(x), jnp.cos(x))
    np.testing.assert_array_equal(jax.jacfwd(jax.vmap(runs_minor))(x).reshape(x.size, x.size), np.eye(x.size))
    np.testing.assert_array_equal(jax.vmap(jax.grad(lambda a: jnp.sum(runs_minor(a) ** 2)))(x), 2 * x)


def _layout_hints(f, *args) -> list[str]:
    """The result layouts (minor to major) of the layout hints in ``f``'s lowered program."""
    text = jax.jit(f).lower(*args).as_text()
    return re.findall(r"@LayoutConstraint\(.*?result_layouts = \[dense<\[([\d, ]+)\]>", text)


def test_runs_minor_asks_for_the_run_axis_minor_in_small_batches_only():
    assert _layout_hints(jax.vmap(runs_minor), jnp.zeros((RUNS_MINOR_MAX, 28))) == ["0, 1"]
    assert _layout_hints(jax.vmap(runs_minor), jnp.zeros((8, 2, 3))) == ["0, 2, 1"]
    assert _layout_hints(jax.vmap(runs_minor), jnp.zeros((RUNS_MINOR_MAX + 1, 28))) == []
    assert _layout_hints(jax.vmap(runs_minor), jnp.zeros((8,))) == []  # per-run scalars: nothing to order
    assert _layout_hints(runs_minor, jnp.zeros((4, 28))) == []  # unbatched


def _group(n: int, steps: int = 20):
    ctrl = jf.controller("proposed")
    params, world, ref = ctrl.default_params(), jf.world("default"), jf.sinusoid(0.5)
    lam = jnp.linspace(1e4, 4e4, n)

    def one(lam_i, seed):
        r = jf.simulate(ctrl, params, world.replace(membrane=world.membrane.replace(lam=lam_i)), ref,
                        jax.random.PRNGKey(seed), n_steps=steps, options=jf.SimOptions(record=False))
        return r.acc.sum_e2, r.ctrl_state.w

    return jax.jit(jax.vmap(one)), (lam, jnp.arange(n))


def _carried_weight_layouts(f, args, runs: int) -> set[str]:
    """The layouts of the ``(runs, 28)`` float64 arrays that the compiled program's loops carry."""
    hlo = f.lower(*args).compile().as_text()
    loops = " ".join(line for line in hlo.splitlines() if "while(" in line)
    return set(re.findall(rf"f64\[{runs},28\]\{{([01,]+)\}}", loops))


def test_simulation_carries_a_groups_weights_runs_minor(monkeypatch):
    # The hint reaches the compiled loop: a sweep group's carried (32, 28) RBF weights are stored
    # runs-minor ({0,1}); without the hint XLA keeps them row-major. Same values either way.
    from jaxforce.sweep.legacy import CPU_MAP_BATCH

    assert CPU_MAP_BATCH <= RUNS_MINOR_MAX, "the sweep runner's CPU groups must get the layout hint"
    f, args = _group(CPU_MAP_BATCH)
    assert _carried_weight_layouts(f, args, CPU_MAP_BATCH) == {"0,1"}
    s, w = f(*args)
    sim = sys.modules["jaxforce.simulate"]
    monkeypatch.setattr(sim, "runs_minor", lambda x: x)
    jax.clear_caches()
    f0, _ = _group(CPU_MAP_BATCH)
    assert _carried_weight_layouts(f0, args, CPU_MAP_BATCH) == {"1,0"}
    s0, w0 = f0(*args)
    assert np.array_equal(s, s0) and np.array_equal(w, w0)
    assert np.any(w != 0)  # the weights learned something
