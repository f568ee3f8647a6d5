"""The pieces of the learning controller: front-end filters, RBFNN, SMC projection, composition."""

import jax
import jax.numpy as jnp
import json

import numpy as np
import pytest

import jaxforce as jf
from jaxforce.controllers import rbfnn, signals, smc
from jaxforce.controllers.feedback import lyapunov_pb


def test_filtered_derivative_of_a_ramp_converges_to_slope():
    st = signals.diff_init()
    Ts = 1e-3
    for k in range(400):
        d, st = signals.diff_update(st, 0.3 * k * Ts, 40.0, Ts)
    assert float(d) == pytest.approx(0.3, rel=1e-9)
    d0, _ = signals.diff_update(signals.diff_init(), 5.0, 40.0, Ts)
    assert float(d0) == 0.0  # no previous sample: no spurious derivative


def test_rbf_features_shape_and_bias():
    p = jf.RBFParams()
    phi = rbfnn.features(p, jnp.array([2.5e-4, 0.0, 0.0]))
    assert phi.shape == (p.n_weights,) and float(phi[0]) == 1.0
    assert np.all((np.asarray(phi[1:]) > 0) & (np.asarray(phi[1:]) <= 1))
    # the centre closest to chi gets the largest activation
    z = np.array([0.5, 0.0, 0.0])
    assert np.argmax(np.asarray(phi[1:])) == np.argmin(np.sum((np.asarray(p.centres) - z) ** 2, axis=1))


def test_learning_law_increases_output_for_positive_error():
    p = jf.RBFParams(kappa=1e5)
    w = jnp.zeros(p.n_weights)
    phi = rbfnn.features(p, jnp.array([2e-4, 1e-4, 0.1]))
    w1 = rbfnn.learn(p, w, phi, 1e-5, 1e-3)
    assert float(w1 @ phi) > 0.0  # e > 0 (force too low): u_NN grows


def test_compose_sums_the_pieces_and_each_owns_its_state():
    from jaxforce.controllers import piece_state

    c = jf.compose(jf.Feedback(), jf.RBFNN(), jf.SMC())
    assert c == jf.controller("proposed").__class__(c.pieces, "feedback+rbfnn+smc")
    p, w = c.default_params(), jf.world()
    r = jf.simulate(c, p, w, jf.sinusoid(1.0), n_steps=300)
    np.testing.assert_allclose(r.traj.u, r.traj.u_F + r.traj.u_NN + r.traj.u_s, rtol=1e-13, atol=1e-15)
    assert piece_state(c, r.ctrl_state, "rbfnn").shape == (p.rbf.n_weights,)
    assert float(piece_state(c, r.ctrl_state, "smc")) > 0.0  # the adaptive gain grew
    # same results as the registered proposed controller
    r0 = jf.simulate(jf.controller("proposed"), p, w, jf.sinusoid(1.0), n_steps=300)
    np.testing.assert_array_equal(r.traj.F, r0.traj.F)


def test_compose_refuses_pieces_out_of_order_and_register_checks_the_protocol():
    with pytest.raises(jf.ParameterError, match="Feedback"):
        jf.compose(jf.SMC(), jf.Feedback())
    with pytest.raises(jf.ParameterError, match="at least one"):
        jf.compose()
    with pytest.raises(jf.ParameterError, match="exists"):
        jf.register_controller("proposed", jf.controller("wo_smc"))
    with pytest.raises(jf.ParameterError, match="protocol"):
        jf.register_controller("broken", object())


def test_a_users_controller_plugs_in_through_the_registry():
    import dataclasses

    from jaxforce.controllers import registry

    @dataclasses.dataclass(frozen=True)
    class Constant:  # u = 1 V, no state
        name: str = "constant_test"

        def default_params(self):
            return {"u0": jnp.asarray(1.0)}

        def check(self, params):
            pass

        def init(self, params):
            return jnp.zeros(())

        def step(self, params, state, meas, ref, Ts):
            return params["u0"] + 0.0 * meas.F, state, jf.controllers.make_aux(meas.F, u_F=params["u0"])

    jf.register_controller("constant_test", Constant())
    try:
        c = jf.controller("constant_test")
        r = jf.simulate(c, c.default_params(), jf.world("ideal"), jf.sinusoid(0.5), n_steps=50)
        assert np.all(np.asarray(r.traj.u) == 1.0)
    finally:
        registry._REGISTRY.pop("constant_test")


def test_projection_keeps_gain_bounded():
    theta, v = 0.1, 0.02
    sp = jf.SMCParams(rho=1e6, theta=theta, v_proj=v)
    rho = jax.jit(lambda r: jax.lax.fori_loop(0, 20000, lambda _, r: smc.smc_step(sp, r, 1e-3, 1e-3)[1], r))(0.0)
    assert theta <= float(rho) <= theta + v + 1e-12
    # inside the bound the projection is the identity; beyond it, the update points back
    assert float(smc.projection(0.05, 1.0, theta, v)) == 1.0
    assert float(smc.projection(theta + v, 1.0, theta, v)) == pytest.approx(0.0, abs=1e-12)


def test_exact_and_smoothed_sign():
    assert float(smc.smooth_sign(-3e-6, 0.0)) == -1.0
    assert float(smc.smooth_sign(0.0, 0.0)) == 0.0
    np.testing.assert_allclose(smc.smooth_sign(1e-6, 1e-6), np.tanh(1.0))
    assert np.isfinite(float(jax.grad(lambda s: smc.smooth_sign(s, 0.0))(0.0)))


def test_sliding_variable_scale():
    # spec: with sensible gains e^T P B is of order 1e-5 for errors of a few mN
    P, PB = lyapunov_pb(jf.LearningParams())
    s = 3e-3 * PB[0] + 1e-4 * PB[1]
    assert 1e-6 < abs(float(s)) < 1e-3


def test_wo_smc_is_the_same_composition_without_smc():
    c, c0 = jf.controller("proposed"), jf.controller("wo_smc")
    p = c.default_params()
    w = jf.world()
    r, r0 = (jf.simulate(k, p, w, jf.sinusoid(1.0), n_steps=400) for k in (c, c0))
    assert np.all(np.asarray(r0.traj.u_s) == 0.0) and np.any(np.asarray(r.traj.u_s) != 0.0)
    np.testing.assert_allclose(r0.traj.u, r0.traj.u_F + r0.traj.u_NN, atol=1e-12)
    # with the SMC gain held at 0 the proposed controller reduces to w/o SMC exactly
    pz = p.replace(smc=p.smc.replace(rho=0.0, rho0=0.0))
    np.testing.assert_allclose(jf.simulate(c, pz, w, jf.sinusoid(1.0), n_steps=400).traj.F, r0.traj.F, atol=1e-15)


def test_unknown_controller():
    with pytest.raises(jf.ParameterError, match="proposed"):
        jf.controller("lqr")


def test_bad_controller_params():
    with pytest.raises(jf.ParameterError, match="FeedbackGains.alpha"):
        jf.FeedbackGains(alpha=0.0)
    with pytest.raises(jf.ParameterError, match="RBFParams.widths"):
        jf.RBFParams(widths=-np.ones(27))
    with pytest.raises(jf.ParameterError, match="centres"):
        jf.RBFParams(centres=np.zeros((5, 2)), widths=np.ones(5))
    with pytest.raises(jf.ParameterError, match="SMCParams.theta"):
        jf.SMCParams(theta=0.0)
    with pytest.raises(jf.ParameterError, match="LearningParams.b_hat"):
        jf.LearningParams(b_hat=float("nan"))


PLUGIN = '''
import dataclasses
import jax.numpy as jnp
import jaxforce as jf


@dataclasses.dataclass(frozen=True)
class Proportional:  # u = kp e
    name: str = "{name}"

    def default_params(self):
        return {{"kp": jnp.asarray(30.0)}}

    def check(self, params):
        pass

    def init(self, params):
        return jnp.zeros(())

    def step(self, params, state, meas, ref, Ts):
        u = params["kp"] * (ref.F_d - meas.F)
        return u, state, jf.controllers.make_aux(meas.F, u_F=u)

{register}
'''


def test_the_cli_finds_a_plugin_controller(tmp_path, monkeypatch, capsys):
    """`jaxforce` runs in its own process: a controller registered in a user's script is not there, so
    it is found through $JAXFORCE_PLUGINS (a module that registers it) or an entry point."""
    import importlib.metadata

    from jaxforce.cli import main
    from jaxforce.controllers import registry

    (tmp_path / "jf_plugin_test.py").write_text(PLUGIN.format(
        name="plugin_p", register='jf.register_controller("plugin_p", Proportional())'))
    (tmp_path / "jf_plugin_ep.py").write_text(PLUGIN.format(name="plugin_ep", register=""))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv(registry.PLUGINS_ENV, "jf_plugin_test")

    class EP:  # what importlib.metadata.entry_points(group=...) yields for an installed package
        name, value = "plugin_ep", "jf_plugin_ep:Proportional"

        def load(self):
            import jf_plugin_ep

            return jf_plugin_ep.Proportional

    real = importlib.metadata.entry_points
    monkeypatch.setattr(registry.metadata, "entry_points",
                        lambda group=None, **kw: [EP()] if group == registry.ENTRY_POINTS else real(group=group, **kw))
    try:
        for name in ("plugin_p", "plugin_ep"):
            assert main(["simulate", "--controller", name, "--duration", "0.05", "--no-plot",
                         "--out", str(tmp_path / name)]) in (0, 1)
            out = capsys.readouterr().out
            assert f"{name} | default world" in out
            # a P controller keeps a steady-state error: its loop never reaches F0, and the report says
            # that the radius it prints there is the certificate's penalty, not an eigenvalue
            assert "(not reached: penalty, not an eigenvalue)" in out
            stab = json.loads((tmp_path / name / "metrics.json").read_text())["stability"]
            assert stab["loop_settled"] and not any(stab["loop_settled"].values())
        # a plugin that does not import is bad input, named
        registry._loaded.discard("jf_plugin_test")
        monkeypatch.setenv(registry.PLUGINS_ENV, "jf_no_such_plugin")
        assert main(["simulate", "--controller", "nobody", "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert "JAXFORCE_PLUGINS: module 'jf_no_such_plugin' cannot be imported" in err and err.count("\n") == 1
    finally:
        for k in ("plugin_p", "plugin_ep"):
            registry._REGISTRY.pop(k, None)
        registry._loaded.clear()
