import numpy as np
import pytest

import jaxforce as jf

CTRL = jf.controller("proposed")
P0 = CTRL.default_params()


@pytest.mark.parametrize(
    "mu,alpha,beta,expected",
    [(10.0, 0.01, 1000.0, True), (0.0, 1.0, 1.0, True), (-0.5, 0.1, 5.0, True),
     (-1.0, 0.01, 100.0, False), (-3.0, 0.01, 100.0, False), (10.0, 0.01, 0.0, False), (10.0, 0.01, -5.0, False)],
)
def test_hurwitz_cases(mu, alpha, beta, expected):
    g = jf.FeedbackGains(mu, alpha, beta)
    assert jf.hurwitz(g) is expected
    # cross-check with the roots of s^2 + k_mu s + k_beta
    roots = np.roots([1.0, (1 + mu) / alpha, beta / alpha])
    assert bool(np.all(roots.real < 0)) is expected


def test_report_on_defaults_is_ok():
    w = jf.world()
    r = jf.simulate(CTRL, P0, w, jf.sinusoid(0.5), duration=2.0)
    rep = jf.stability_report(CTRL, P0, w, r)
    assert rep.ok and rep.hurwitz and rep.P_posdef and rep.P_symmetric
    assert rep.lyap_residual < 1e-12
    assert rep.euler_radius < 1.0
    assert all(r_ < 1.0 for r_ in rep.loop_radius.values())
    t1 = rep.theorem1
    assert 0.0 <= t1["condition_fraction"] <= 1.0 and 0.0 <= t1["v_decrease_fraction"] <= 1.0
    d = rep.as_dict()
    assert d["ok"] is True and "loop_radius" in d
    assert "Hurwitz" in rep.table()


def test_sampled_loop_detects_delay_instability():
    """Gains that are Hurwitz in continuous time but too aggressive for the sampled loop with delay."""
    hot = P0.replace(gains=P0.gains.replace(mu=200.0))
    assert jf.hurwitz(hot.gains)
    rep = jf.stability_report(CTRL, hot, jf.world(), forces=(0.1,))
    assert rep.hurwitz and not rep.discrete_stable and not rep.ok
    # the same gains with no delay and a gentler membrane operating point are a different story:
    calm = jf.stability_report(CTRL, P0, jf.world(delay=0), forces=(0.1,))
    assert calm.discrete_stable


def test_theorem1_condition_grows_with_compensator_gain():
    """With a large fixed compensator gain the condition rho_hat >= |eps| holds more often than with none.

    It does not hold everywhere: eps = u_n* - u_NN contains the inertial term m x''/b (eq. 12),
    which the switching of u_s itself excites, so a larger gain also raises |eps|."""
    w = jf.world("ideal")
    big = P0.replace(smc=P0.smc.replace(rho0=2.0, theta=2.0, rho=0.0))
    small = P0.replace(smc=P0.smc.replace(rho0=0.0, rho=0.0))
    fr = [jf.stability_report(CTRL, p, w, jf.simulate(CTRL, p, w, jf.sinusoid(0.5), duration=1.0), forces=())
          .theorem1["condition_fraction"] for p in (big, small)]
    assert fr[1] < 0.02 and fr[0] > 0.05 and fr[0] > 3 * fr[1]
