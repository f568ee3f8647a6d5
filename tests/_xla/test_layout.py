"""jaxforce._xla: the layout hints are identities in value and derivative, and reach the compiled loop only when switched on."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce._xla import hints
from jaxforce._xla.layout import MAX_GROUP, computed_once, runs_minor
from jaxforce.batch import CPU_GROUP, vmap_runs


def test_predicate_hint_equals_the_plain_predicate():
    p = jnp.asarray(np.random.default_rng(0).normal(size=(5, 7))) > 0
    assert np.array_equal(computed_once(p), p) and np.array_equal(jax.vmap(computed_once)(p), p)


@pytest.mark.parametrize("runs", [1, 4, 33])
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


def _layout_hints(f, *args) -> list[str]:
    """The result layouts (minor to major) of the layout hints in ``f``'s lowered program."""
    text = jax.jit(f).lower(*args).as_text()
    return re.findall(r"@LayoutConstraint\(.*?result_layouts = \[dense<\[([\d, ]+)\]>", text)


def test_runs_minor_orders_batched_arrays_only():
    assert _layout_hints(jax.vmap(runs_minor), jnp.zeros((8, 28))) == ["0, 1"]
    assert _layout_hints(jax.vmap(runs_minor), jnp.zeros((8, 2, 3))) == ["0, 2, 1"]
    assert _layout_hints(jax.vmap(runs_minor), jnp.zeros((8,))) == []  # per-run scalars: nothing to order
    assert _layout_hints(runs_minor, jnp.zeros((4, 28))) == []  # unbatched


def _group(n: int, use_hints, steps: int = 20):
    ctrl = jf.controller("proposed")
    params, world, ref = ctrl.default_params(), jf.world("default"), jf.sinusoid(0.5)

    def one(lam_i, seed):
        r = jf.simulate(ctrl, params, world.replace(membrane=world.membrane.replace(lam=lam_i)), ref,
                        jax.random.PRNGKey(seed), n_steps=steps, options=jf.SimOptions(record=False))
        return r.acc.sum_e2, r.ctrl_state.pieces[1]

    return jax.jit(vmap_runs(one, group=n, hints=use_hints)), (jnp.linspace(1e4, 4e4, n), jnp.arange(n))


def _carried_weight_layouts(f, args, runs: int) -> set[str]:
    """The layouts of the ``(runs, 28)`` float64 arrays that the compiled program's loops carry."""
    hlo = f.lower(*args).compile().as_text()
    loops = " ".join(line for line in hlo.splitlines() if "while(" in line)
    return set(re.findall(rf"f64\[{runs},28\]\{{([01,]+)\}}", loops))


def test_the_batch_runner_switches_the_hints_on_for_cpu_groups_only():
    assert CPU_GROUP <= MAX_GROUP, "the batch runner's CPU groups must get the layout hints"
    f, args = _group(CPU_GROUP, "auto")
    assert _carried_weight_layouts(f, args, CPU_GROUP) == {"0,1"}  # runs-minor carry
    f0, _ = _group(CPU_GROUP, False)
    assert _carried_weight_layouts(f0, args, CPU_GROUP) == {"1,0"}
    (s, w), (s0, w0) = f(*args), f0(*args)
    assert np.array_equal(s, s0) and np.array_equal(w, w0)  # a layout is not a value
    assert np.any(w != 0)  # the weights learned something


def test_the_switch_is_off_outside_the_runner_and_can_be_disabled(monkeypatch):
    assert not hints.active()
    with hints.enabled():
        assert hints.active()
    monkeypatch.setenv("JAXFORCE_XLA_HINTS", "0")
    with hints.enabled():
        assert not hints.active()
