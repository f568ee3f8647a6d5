"""The per-scenario sampled-loop certificate: same number as the report, differentiable, vmappable."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.analysis.certificate import (is_linear, linear_part, linearise, loop_jacobian, loop_radii, loop_radius,
                                           radius_barrier)

CTRL = jf.controller("proposed")
P0 = CTRL.default_params()
W0 = jf.world()


def test_per_scenario_radius_equals_report_for_nominal_membrane():
    rep = jf.stability_report(CTRL, P0, W0, forces=(0.1, 0.2))
    lams = jnp.array([W0.membrane.lam, 3 * W0.membrane.lam, W0.membrane.lam / 3])
    worlds = jax.vmap(lambda lam: W0.replace(membrane=W0.membrane.replace(lam=lam)))(lams)
    radii = loop_radii(CTRL, P0, worlds, jnp.array([0.1, 0.2]))  # loop_radius over worlds x forces
    assert radii.shape == (3, 2)
    np.testing.assert_allclose(np.asarray(radii[0]), [rep.loop_radius[0.1], rep.loop_radius[0.2]], rtol=1e-12)
    assert len(set(np.round(np.asarray(radii[:, 0]), 9))) == 3  # the membrane does enter
    # where the loop settles, 3 s of simulation reach the equilibrium the Newton solve finds
    np.testing.assert_allclose(float(loop_radius(CTRL, P0, W0, 0.1, settle=3.0)), rep.loop_radius[0.1], rtol=1e-12)


def test_radius_detects_instability_and_grad_matches_central_differences():
    """grad of the radius w.r.t. gains and the membrane equals central differences (float64)."""
    settle = 0.01  # a few steps past the controller's start-up reach the same linearisation (see docs)

    def f(t):
        mu, beta, lam = t
        p = P0.replace(gains=P0.gains.replace(mu=mu, beta=beta))
        return loop_radius(CTRL, p, W0.replace(membrane=W0.membrane.replace(lam=lam)), 0.1, settle=settle)

    t0 = (jnp.asarray(10.0), jnp.asarray(1000.0), jnp.asarray(2e4))
    g = jax.jit(jax.grad(f))(t0)  # jitted: one compile (eager differentiation of the loop map is slower)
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


STIFF = W0.replace(membrane=W0.membrane.replace(lam=8e4, gamma=8e4 * 20.0, nu=1.25))


@pytest.mark.parametrize("name", ["proposed", "pid_dob"])
def test_equilibrium_solve_where_the_settle_loses_contact(name):
    """Default gains on stiff tissue at 0.2 N: the linearised loop is unstable, so 3 s of simulation
    leave the operating point (contact lost); the Newton solve still finds the equilibrium, and its
    radius is the Jacobian's there. A loop linearised away from F0 is never certified."""
    ctrl = jf.controller(name)
    p = ctrl.default_params()
    lin = linear_part(ctrl, p)
    assert is_linear(lin) and not is_linear(jf.controller("mfitsmc"))
    r3, F3 = linearise(lin, p, STIFF, 0.2, settle=3.0)
    assert abs(float(F3) / 0.2 - 1) > 0.5  # the simulated settle left the operating point
    assert float(r3) >= 1.0 + abs(float(F3) / 0.2 - 1) - 1e-12  # ... and is refused
    r, F_eq = linearise(lin, p, STIFF, 0.2)
    assert float(F_eq) == pytest.approx(0.2, rel=1e-12)
    J, _ = loop_jacobian(lin, p, jf.analysis.certificate.linear_world(STIFF), jnp.asarray(0.2), 2, 8)
    eig = np.abs(np.linalg.eigvals(np.asarray(jf.analysis.certificate.deflate(J))))
    assert 1.0 < float(r) < 10.0 and float(r) == pytest.approx(eig.max(), rel=1e-12)
    # on the default membrane both points agree
    np.testing.assert_allclose(float(linearise(lin, p, W0, 0.2)[0]), float(linearise(lin, p, W0, 0.2, settle=3.0)[0]),
                               rtol=1e-9)


SOFT = W0.replace(membrane=W0.membrane.replace(lam=1.39e4, gamma=1.5 * 60.6 * 1.39e4, nu=1.38))


def test_equilibrium_solve_keeps_contact_on_soft_tissue():
    """A PID+DOB set (the round-3 box set's gains) on soft, damped tissue at 0.02 N: its loop is stable
    and 3 s of simulation settle at F0. The Newton solve used to start from the start-up state, where
    the first step threw the tool off the tissue (F = 0, radius 2: "not certified"); with the tool
    pinned at F0's indentation for the first steps it finds the same equilibrium and radius."""
    ctrl = jf.controller("pid_dob")
    p = ctrl.default_params().replace(kp=16.744, ki=960.63, kd=4.1201e-4, f_q=64.486)
    r3, F3 = linearise(ctrl, p, SOFT, 0.02, settle=3.0)
    assert float(F3) == pytest.approx(0.02, rel=1e-9) and float(r3) < 0.99
    r, F_eq = linearise(ctrl, p, SOFT, 0.02)
    assert float(F_eq) == pytest.approx(0.02, rel=1e-12)
    assert float(r) == pytest.approx(float(r3), rel=1e-9)


def test_radius_at_the_equilibrium_has_the_implicit_derivative():
    """grad of the Newton-solved radius (gains, and the stiffness, which moves the equilibrium) equals
    central differences, on a stable and on an unstable loop."""
    def f(t, world):
        mu, lam = t
        p = P0.replace(gains=P0.gains.replace(mu=mu))
        return loop_radius(CTRL, p, world.replace(membrane=world.membrane.replace(lam=lam)), 0.1)

    # the world is an argument, so both worlds share one compiled value and one compiled gradient
    fj, gj = jax.jit(f), jax.jit(jax.grad(f))
    for world, mu0 in ((W0, 10.0), (STIFF, 10.0)):
        t0 = (jnp.asarray(mu0), jnp.asarray(float(world.membrane.lam)))
        g = gj(t0, world)
        for i, h in enumerate((1e-4, 1e-2 * float(t0[1]) * 1e-3)):
            plus = tuple(a + h if j == i else a for j, a in enumerate(t0))
            minus = tuple(a - h if j == i else a for j, a in enumerate(t0))
            fd = float((fj(plus, world) - fj(minus, world)) / (2 * h))
            assert np.isfinite(float(g[i])) and float(g[i]) != 0.0
            assert float(g[i]) == pytest.approx(fd, rel=1e-5), (i, float(g[i]), fd)


def test_floats_and_arrays_of_the_same_params_share_one_compiled_loop():
    # A start read from a file or preset holds Python floats (traced weakly typed); a tuned point holds
    # arrays where it was tuned. Certifying both used to trace and compile the loop twice (~10 s per
    # set and point in `jaxforce tune`).
    from jaxforce._pytree import strong_floats

    conv = strong_floats(P0)
    assert any(type(v) is float for v in jax.tree_util.tree_leaves(P0))
    assert not any(isinstance(v, float) or getattr(v, "weak_type", False) for v in jax.tree_util.tree_leaves(conv))
    assert jax.tree_util.tree_all(jax.tree_util.tree_map(lambda a, b: bool(np.all(np.asarray(a) == b)), conv, P0))
    tuned = P0.replace(gains=jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype=jnp.float64), P0.gains))
    w = W0.replace(membrane=W0.membrane.replace(lam=W0.membrane.lam * 1.2345))  # a loop no other test compiled
    traces = []
    count = lambda event, secs, **kw: traces.append(event) if event == "/jax/core/compile/jaxpr_trace_duration" else None
    r_floats = float(loop_radius(CTRL, P0, w, 0.1))
    jax.monitoring.register_event_duration_secs_listener(count)
    try:
        r_tuned = float(loop_radius(CTRL, tuned, w, 0.1))
    finally:
        jax.monitoring.unregister_event_duration_listener(count)
    assert r_tuned == r_floats and traces == []
