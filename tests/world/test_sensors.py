import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.world.sensors import amplifier_update, measure_force, measure_position


def test_force_noise_scale_and_seed():
    s = jf.Sensors(force_noise=5e-4)
    n = jax.random.normal(jax.random.PRNGKey(3), (20000,))
    m = np.asarray(measure_force(0.1, n, s))
    assert abs(m.mean() - 0.1) < 3 * 5e-4 / np.sqrt(len(m))
    assert m.std() == pytest.approx(5e-4, rel=0.03)
    r1 = jf.simulate(jf.controller("proposed"), jf.controller("proposed").default_params(), jf.world(),
                     jf.sinusoid(), jax.random.PRNGKey(7), n_steps=200)
    r2 = jf.simulate(jf.controller("proposed"), jf.controller("proposed").default_params(), jf.world(),
                     jf.sinusoid(), jax.random.PRNGKey(7), n_steps=200)
    np.testing.assert_array_equal(r1.traj.F_meas, r2.traj.F_meas)  # same key, same noise


def test_encoder_quantisation():
    s = jf.Sensors(encoder_res=1e-7)
    x = jnp.array([0.0, 0.4e-7, 0.6e-7, 2.26e-6])
    np.testing.assert_allclose(measure_position(x, s), [0.0, 0.0, 1e-7, 2.3e-6], atol=1e-15)
    np.testing.assert_array_equal(measure_position(x, jf.Sensors(encoder_res=0.0)), x)


def test_amplifier_first_order_step():
    s = jf.Sensors(amp_filter=True, amp_cutoff=100.0)
    h, y = 1e-4, 0.0
    for _ in range(16):  # 1.6 ms ~ one time constant (1 / (2 pi 100 Hz) = 1.59 ms)
        y = amplifier_update(y, 1.0, h, s)
    assert float(y) == pytest.approx(1 - np.exp(-2 * np.pi * 100 * 1.6e-3), rel=1e-12)
    assert float(amplifier_update(0.3, 1.0, h, jf.Sensors())) == 1.0  # off: passes through


def test_harsh_world_lags_the_measured_force():
    c = jf.controller("pid_dob")
    w = jf.world("harsh").replace(sensors=jf.world("harsh").sensors.replace(force_noise=0.0))
    r = jf.simulate(c, c.default_params(), w, jf.sinusoid(1.0), n_steps=600)
    F, Fm = np.asarray(r.traj.F), np.asarray(r.traj.F_meas)
    rising = np.diff(F) > 0
    assert np.mean(Fm[1:][rising] < F[1:][rising]) > 0.9  # a low-pass lags a rising signal


def test_bad_sensors():
    with pytest.raises(jf.ParameterError, match="Sensors.force_noise"):
        jf.Sensors(force_noise=-1.0)
    with pytest.raises(jf.ParameterError, match="Sensors.amp_cutoff"):
        jf.Sensors(amp_cutoff=0.0)
