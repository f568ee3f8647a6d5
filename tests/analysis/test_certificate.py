"""The per-scenario sampled-loop certificate: same number as the report, differentiable, vmappable."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.analysis.certificate import loop_radius, radius_barrier

CTRL = jf.controller("proposed")
P0 = CTRL.default_params()
W0 = jf.world()


def test_per_scenario_radius_equals_report_for_nominal_membrane():
    rep = jf.stability_report(CTRL, P0, W0, forces=(0.1,))
    lams = jnp.array([W0.membrane.lam, 3 * W0.membrane.lam, W0.membrane.lam / 3])
    worlds = jax.vmap(lambda lam: W0.replace(membrane=W0.membrane.replace(lam=lam)))(lams)
    radii = jax.vmap(lambda w: loop_radius(CTRL, P0, w, 0.1))(worlds)
    assert radii.shape == (3,)
    np.testing.assert_allclose(float(radii[0]), rep.loop_radius[0.1], rtol=1e-12)
    assert len(set(np.round(np.asarray(radii), 9))) == 3  # the membrane does enter
    # a settle of a few steps past the start-up gives the report's 3 s linearisation (used by the grad test)
    np.testing.assert_allclose(float(loop_radius(CTRL, P0, W0, 0.1, settle=0.01)), rep.loop_radius[0.1], rtol=1e-9)


def test_radius_detects_instability_and_grad_matches_central_differences():
    """grad of the radius w.r.t. gains and the membrane equals central differences (float64)."""
    settle = 0.01  # a few steps past the controller's start-up reach the same linearisation (see docs)

    def f(t):
        mu, beta, lam = t
        p = P0.replace(gains=P0.gains.replace(mu=mu, beta=beta))
        return loop_radius(CTRL, p, W0.replace(membrane=W0.membrane.replace(lam=lam)), 0.1, settle=settle)

    t0 = (jnp.asarray(10.0), jnp.asarray(1000.0), jnp.asarray(2e4))
    g = jax.grad(f)(t0)
    fj = jax.jit(f)
    for i, h in enumerate((1e-4, 1e-2, 1.0)):
        plus = tuple(a + h if j == i else a for j, a in enumerate(t0))
        minus = tuple(a - h if j == i else a for j, a in enumerate(t0))
        fd = float((fj(plus) - fj(minus)) / (2 * h))
        assert np.isfinite(float(g[i])) and float(g[i]) != 0.0
        assert float(g[i]) == pytest.approx(fd, rel=1e-5), (i, float(g[i]), fd)
    # the same function says unstable for the report's delay-unstable gains
    assert float(fj((jnp.asarray(200.0), t0[1], t0[2]))) > 1.0


def test_barrier_is_smooth_and_monotone():
    r = jnp.linspace(0.5, 1.5, 101)
    b = radius_barrier(r, 1.0, 0.02)
    assert np.all(np.diff(np.asarray(b)) > 0)
    assert float(radius_barrier(0.9, 1.0, 0.02)) < 1e-2 and float(radius_barrier(1.0, 1.0, 0.02)) == pytest.approx(np.log(2))
    assert np.isfinite(float(jax.grad(radius_barrier)(1.2, 1.0, 0.02)))
    with pytest.raises(jf.ParameterError, match="width"):
        radius_barrier(0.9, 1.0, 0.0)
