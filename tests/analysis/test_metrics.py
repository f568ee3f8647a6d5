import jax
import numpy as np

import jaxforce as jf
from jaxforce.analysis.metrics import error_stats


def test_zero_effort_share_is_zero_not_nan():
    c = jf.controller("pid_dob")  # no RBFNN, no SMC
    m = jf.metrics(jf.simulate(c, c.default_params(), jf.world(), jf.sinusoid(), n_steps=300))
    assert float(m.effort_nn) == 0.0 and float(m.effort_s) == 0.0 and float(m.nn_share) == 0.0
    assert np.isfinite(float(m.v_decrease_fraction))


def test_maxae_percent_and_trajectory_stats_agree():
    c = jf.controller("proposed")
    r = jf.simulate(c, c.default_params(), jf.world(), jf.sinusoid(1.0), jax.random.PRNGKey(0), n_steps=1500)
    m = jf.metrics(r)
    assert float(m.maxae_pct) == float(m.maxae) / 0.2 * 100
    st = error_stats(r.traj)
    np.testing.assert_allclose([st["rmse"], st["mae"], st["maxae"]], [m.rmse, m.mae, m.maxae], rtol=1e-10)
    late = error_stats(r.traj, t_from=1.0)
    assert late["maxae"] <= st["maxae"]
    e = np.abs(np.asarray(r.traj.F_d) - np.asarray(r.traj.F))
    assert float(m.maxae_t) == float(r.traj.t[np.argmax(e)]) > 0.0  # when the run's worst error happened
    d = jf.metrics_dict(m)
    assert set(d) == set(jf.Metrics._fields) and isinstance(d["rmse"], float)
