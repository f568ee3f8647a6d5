"""PID + DOB baseline: Q-filter design, observer structure, closed-loop tracking."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.controllers.pid_dob import biquad_response, biquad_step, q_filter, q_inverse_model
from tests.helpers import run_metrics

TS = 1e-3


def _run(p, freq=1.0, duration=2.0, allow_unstable=False):
    return run_metrics("pid_dob", p, freq, duration, allow_unstable)


def test_registered():
    ctrl = jf.controller("pid_dob")
    assert isinstance(ctrl, jf.PIDDOB) and ctrl.name == "pid_dob"
    assert isinstance(ctrl.default_params(), jf.PIDDOBParams)
    hash(ctrl)


def test_q_filter_minus_3db_at_150hz():
    q = q_filter(jf.PIDDOBParams(), TS)
    mag = lambda f: float(jnp.abs(biquad_response(q, f, TS)))  # noqa: E731
    assert mag(150.0) == pytest.approx(1.0 / np.sqrt(2.0), rel=1e-9)
    assert mag(0.0) == pytest.approx(1.0, rel=1e-12)
    assert mag(1.0) > 0.9999 and mag(100.0) > 1 / np.sqrt(2) > mag(200.0)
    # Butterworth: no resonant peak anywhere below Nyquist
    f = np.linspace(0.0, 499.0, 2000)
    assert np.all(np.abs(np.asarray(biquad_response(q, f, TS))) <= 1.0 + 1e-12)


def test_q_filter_cutoff_follows_parameter():
    q = q_filter(jf.PIDDOBParams(f_q=60.0), TS)
    assert float(jnp.abs(biquad_response(q, 60.0, TS))) == pytest.approx(1 / np.sqrt(2), rel=1e-9)


def test_q_times_inverse_model_is_q_over_nominal_plant():
    """``Q P_n^-1`` equals ``Q`` times the (plain) Tustin image of ``(m s^2 + c s) / b``."""
    p = jf.PIDDOBParams()
    K = 2.0 / TS
    for f in (0.5, 10.0, 120.0):
        z = np.exp(2j * np.pi * f * TS)
        s = K * (z - 1) / (z + 1)
        expected = biquad_response(q_filter(p, TS), f, TS) * (0.1 * s**2 + 20.0 * s) / 0.2
        np.testing.assert_allclose(complex(biquad_response(q_inverse_model(p, TS), f, TS)), expected, rtol=1e-9)


def test_biquad_step_matches_response():
    """The time-domain section reproduces its frequency response (steady-state sinusoid)."""
    q = q_filter(jf.PIDDOBParams(), TS)
    f = 80.0
    n = 4000
    x = np.sin(2 * np.pi * f * TS * np.arange(n))

    def body(st, xi):
        y, st = biquad_step(q, st, xi)
        return st, y

    _, y = jax.lax.scan(body, jnp.zeros(2), jnp.asarray(x))
    amp = np.max(np.abs(np.asarray(y)[-500:]))
    assert amp == pytest.approx(float(jnp.abs(biquad_response(q, f, TS))), rel=2e-3)


def _nominal_response(u, d=0.0, sub=50):
    """Sampled position of the nominal plant ``m x'' + c x' = b (u - d)`` under a zero-order hold."""
    h = TS / sub

    def sample(y, uk):
        def f(_, y):
            x, v = y
            a = (0.2 * (uk - d) - 20.0 * v) / 0.1
            return x + h * v + 0.5 * h * h * a, v + h * a  # fine steps: the exact ZOH response to 1e-6

        y = jax.lax.fori_loop(0, sub, f, y)
        return y, y[0]

    _, x = jax.lax.scan(sample, (jnp.zeros(()), jnp.zeros(())), jnp.asarray(u))
    return jnp.concatenate([jnp.zeros(1), x[:-1]])  # x_k depends on u_0..u_{k-1}


def _estimates(u, x):
    """The DOB estimate (command with zero PID gains, no delay) when the input history is ``u``."""
    ctrl = jf.PIDDOB(delay=0)
    p = jf.PIDDOBParams(kp=0.0, ki=0.0, kd=0.0)
    u_prev = jnp.concatenate([jnp.zeros(1), jnp.asarray(u)[:-1]])

    def body(st, inp):
        uk_prev, xk = inp
        st = st._replace(u_hist=jnp.array([uk_prev]))
        uk, st, _ = ctrl.step(p, st, jf.Measurement(jnp.zeros(()), xk), jf.RefSample(jnp.zeros(()), jnp.zeros(())), TS)
        return st, uk

    _, d_hat = jax.lax.scan(body, ctrl.init(p), (u_prev, x))
    return np.asarray(d_hat)


def test_observer_estimates_input_disturbance_of_nominal_plant():
    """On its own nominal plant the observer sees (almost) nothing; a 0.5 V input offset it recovers."""
    t = np.arange(3000) * TS
    u = 2.0 * np.sin(2 * np.pi * 2.0 * t)
    clean = _estimates(u, _nominal_response(u))[1000:]
    assert np.max(np.abs(clean)) < 0.02 * np.max(np.abs(u))
    offset = _estimates(u, _nominal_response(u, d=0.5))[1000:]
    assert np.mean(offset) == pytest.approx(0.5, abs=0.01)
    assert np.max(np.abs(offset - 0.5)) < 0.05


def test_tracks_on_default_world():
    """Stable and tracking at 1 Hz, the hardest frequency.

    Bound: RMSE < 5 mN (5 % of the 0.1 N amplitude, half the paper's hardware
    PID+DOB value at 1 Hz); measured about 1.3 mN. A loop past its stability
    edge limit-cycles with RMSE > 40 mN (next test).
    """
    m, status = _run(jf.PIDDOBParams())
    assert int(status.code) == 0
    assert float(m.rmse) < 5e-3
    assert float(m.maxae) < 0.02


def test_gain_beyond_stability_edge_fails_the_bound():
    m, _ = _run(jf.PIDDOBParams(kp=200.0))
    assert float(m.rmse) > 2e-2


def test_observer_reduces_the_error():
    """With the Q-filter at 0.05 Hz the observer does nothing within 2 s; at 150 Hz it halves the error."""
    on, _ = _run(jf.PIDDOBParams())
    off, _ = _run(jf.PIDDOBParams(f_q=0.05))
    assert float(on.rmse) < 0.6 * float(off.rmse)


def test_check_refuses_q_filter_above_nyquist():
    ctrl = jf.controller("pid_dob")
    with pytest.raises(jf.ParameterError, match="f_q"):
        ctrl.check(jf.PIDDOBParams(f_q=600.0))
    with pytest.raises(jf.ParameterError, match="kp"):
        jf.PIDDOBParams(kp=-1.0)
