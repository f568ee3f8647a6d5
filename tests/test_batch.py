"""jaxforce.batch: the one batch runner equals a plain vmap, with or without groups and hints."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.batch import CPU_GROUP, Sharded, group_size, vmap_runs


def _point(ctrl, steps=50):
    params, world, ref = ctrl.default_params(), jf.world("default"), jf.sinusoid(0.5)

    def point(lam, seed):
        w = world.replace(membrane=world.membrane.replace(lam=lam))
        r = jf.simulate(ctrl, params, w, ref, jax.random.PRNGKey(seed), n_steps=steps,
                        options=jf.SimOptions(record=False), allow_unstable=True)
        return {"sum_e2": r.acc.sum_e2, "code": r.status.code}

    return point


@pytest.mark.parametrize("name", ["proposed", "pid_dob"])
def test_groups_with_remainder_and_hints_equal_one_vmap(name):
    point = _point(jf.controller(name))
    lam, seeds = jnp.linspace(1e4, 4e4, 10), jnp.arange(10, dtype=jnp.int32)
    plain = jax.jit(jax.vmap(point))(lam, seeds)
    for group, hints in ((4, True), (4, False), (0, "auto")):  # 2 groups of 4 + a remainder of 2
        got = jax.jit(vmap_runs(point, group=group, hints=hints))(lam, seeds)
        np.testing.assert_array_equal(np.asarray(got["sum_e2"]), np.asarray(plain["sum_e2"]))
        np.testing.assert_array_equal(np.asarray(got["code"]), np.asarray(plain["code"]))


def test_shared_arguments_and_gradients():
    ctrl = jf.controller("proposed")
    world, ref = jf.world("default"), jf.sinusoid(0.5)

    def loss(mu, lam):
        p = ctrl.default_params()
        p = p.replace(gains=p.gains.replace(mu=mu))
        r = jf.simulate(ctrl, p, world.replace(membrane=world.membrane.replace(lam=lam)), ref, n_steps=40,
                        options=jf.SimOptions(record=False))
        return r.acc.sum_e2

    lam = jnp.linspace(1e4, 4e4, 6)
    f = lambda mu, group: jnp.sum(vmap_runs(loss, (None, 0), group=group)(mu, lam))
    # jitted: one compile per gradient program (eager differentiation dispatches the scan op by op, ~1.6x the time)
    g_plain = jax.jit(jax.grad(lambda mu: jnp.sum(jax.vmap(loss, (None, 0))(mu, lam))))(10.0)
    for group in (0, 4):
        np.testing.assert_allclose(jax.jit(jax.grad(f), static_argnums=1)(10.0, group), g_plain, rtol=1e-12)


def test_sharded_runner_equals_vmap_and_group_size_follows_the_devices():
    from jaxforce._xla.flags import usable_cores

    point = _point(jf.controller("proposed"), steps=30)
    n = 2 * max(1, len(jax.devices()))
    run = Sharded(point, [(np.float64, ()), (np.int32, ())], n)
    lam, seeds = np.linspace(1e4, 4e4, n), np.arange(n, dtype=np.int32)
    got = run(lam, seeds)
    want = jax.vmap(point)(jnp.asarray(lam), jnp.asarray(seeds))
    np.testing.assert_array_equal(got["sum_e2"], np.asarray(want["sum_e2"]))
    assert run.compile_s > 0
    assert group_size() == (CPU_GROUP if len(jax.local_devices()) >= usable_cores() else 0)


def test_bad_in_axes():
    with pytest.raises(ValueError, match="in_axes"):
        vmap_runs(lambda a: a, in_axes=1)(jnp.zeros(3))
