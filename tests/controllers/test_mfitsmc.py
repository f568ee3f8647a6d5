"""MFITSMC baseline: TDE stability condition, control law, closed-loop tracking."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from tests.helpers import run_metrics
from jaxforce.controllers.mfitsmc import sig


def _run(p, freq=1.0, duration=2.0, allow_unstable=False):
    return run_metrics("mfitsmc", p, freq, duration, allow_unstable)


def test_registered():
    ctrl = jf.controller("mfitsmc")
    assert isinstance(ctrl, jf.MFITSMC) and ctrl.name == "mfitsmc"
    hash(ctrl)


def test_default_gains_satisfy_tde_condition():
    p = jf.MFITSMCParams()
    assert float(jf.tde_factor(p.g_bar, p.g_max)) < 1.0
    assert jf.tde_stable(p)
    jf.controller("mfitsmc").check(p)  # does not raise
    # margin: the default g_bar is well above the g_max / 2 edge
    assert p.g_bar > 1.5 * p.g_max / 2


def test_tde_factor_values():
    assert float(jf.tde_factor(10.0, 12.0)) == pytest.approx(0.2)
    assert float(jf.tde_factor(10.0, 20.0)) == pytest.approx(1.0)
    assert float(jf.tde_factor(4.0, 12.0)) == pytest.approx(2.0)
    assert not jf.tde_stable(jf.MFITSMCParams(g_bar=6.0))  # g_max = 12 = 2 g_bar: on the edge
    assert jf.tde_stable(jf.MFITSMCParams(g_bar=6.1))


def test_check_refuses_g_bar_below_half_g_max():
    with pytest.raises(jf.ParameterError, match="g_bar"):
        jf.controller("mfitsmc").check(jf.MFITSMCParams(g_bar=4.0))
    with pytest.raises(jf.ParameterError, match="g_bar"):
        _run(jf.MFITSMCParams(g_bar=4.0))  # simulate runs the check


def test_sig():
    np.testing.assert_allclose(np.asarray(sig(jnp.array([-4.0, 0.0, 9.0]), 0.5)), [-2.0, 0.0, 3.0])
    g = jax.grad(lambda y: sig(y, 0.5))(0.0)
    assert np.isfinite(float(g))


def test_first_step_is_the_documented_law():
    """From zero state, ``u_0 = g_bar^-1 (de + k1 e + k2 sig(e) + K1 s + K2 sig(s))`` with ``s = e + Ts(...)``."""
    ctrl = jf.controller("mfitsmc")
    p = jf.MFITSMCParams()
    Ts = 1e-3
    st = ctrl.init(p)
    e = 0.01
    u, st, aux = ctrl.step(p, st, jf.Measurement(jnp.asarray(0.0), jnp.asarray(0.0)),
                           jf.RefSample(jnp.asarray(e), jnp.asarray(0.3)), Ts)
    rate = p.k1 * e + p.k2 * np.sqrt(e)
    s = e + Ts * rate
    de = 0.3  # first sample: the front-end derivative of F is 0, so de = dF_d
    expected = (de + rate + p.K1 * s + p.K2 * np.sqrt(s)) / p.g_bar
    assert float(u) == pytest.approx(expected, rel=1e-12)
    assert float(aux.s) == pytest.approx(s, rel=1e-12)
    # second step: the TDE adds the previous command
    u2, _, _ = ctrl.step(p, st, jf.Measurement(jnp.asarray(0.0), jnp.asarray(0.0)),
                         jf.RefSample(jnp.asarray(e), jnp.asarray(0.0)), Ts)
    s2 = s + Ts * rate
    assert float(u2) == pytest.approx(float(u) + (rate + p.K1 * s2 + p.K2 * np.sqrt(s2)) / p.g_bar, rel=1e-12)


def test_command_is_clipped():
    ctrl = jf.controller("mfitsmc")
    p = jf.MFITSMCParams(u_max=1.0)
    u, _, _ = ctrl.step(p, ctrl.init(p), jf.Measurement(jnp.asarray(0.0), jnp.asarray(0.0)),
                        jf.RefSample(jnp.asarray(100.0), jnp.asarray(0.0)), 1e-3)
    assert float(u) == 1.0


def test_tracks_on_default_world():
    """Stable and tracking at 1 Hz.

    Bound: RMSE < 6 mN (6 % of the 0.1 N amplitude, a fifth of the paper's
    hardware MFITSMC value at 1 Hz); measured about 2.4 mN. Gains that fail the
    TDE condition limit-cycle with RMSE > 40 mN (next test).
    """
    m, status = _run(jf.MFITSMCParams())
    assert int(status.code) == 0
    assert float(m.rmse) < 6e-3
    assert float(m.maxae) < 0.03


def test_gains_failing_tde_condition_do_not_track():
    m, _ = _run(jf.MFITSMCParams(g_bar=4.0), allow_unstable=True)
    assert float(m.rmse) > 2e-2
