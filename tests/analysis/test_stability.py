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


def test_report_on_defaults_static_verdicts_pass_theorem1_fails():
    """The default gains pass Property 1, Lyapunov and both discrete checks; along a run the
    hypothesis of Theorem 1 holds on a few steps only, so that verdict, and the report, FAIL."""
    w = jf.world()
    r = jf.simulate(CTRL, P0, w, jf.sinusoid(0.5), duration=1.0)
    rep = jf.stability_report(CTRL, P0, w, r)
    v = rep.verdicts
    assert v["property1"] and v["lyapunov"] and v["euler"] and v["sampled_loop"]
    assert rep.lyap_residual < 1e-12 and rep.euler_radius < 1.0
    assert all(r_ < 1.0 for r_ in rep.loop_radius.values())
    t1 = rep.theorem1
    assert t1["condition_fraction"] < rep.theorem1_min_fraction
    assert v["theorem1"] is False and not rep.ok and rep.failed == ["theorem1"]
    d = rep.as_dict()
    assert d["ok"] is False and d["verdicts"]["theorem1"] is False and d["verdicts"]["property1"] is True
    text = rep.table()
    assert "NOT OK" in text and "[FAIL] Theorem 1" in text and "[pass] Property 1 (Hurwitz)" in text
    # the verdict is the documented criterion: the same run passes a criterion it meets
    lax_rep = jf.stability_report(CTRL, P0, w, r, forces=(), theorem1_min_fraction=t1["condition_fraction"])
    assert lax_rep.verdicts["theorem1"] is True and lax_rep.ok
    # without a run the report is the static certificate, and it passes
    static = jf.stability_report(CTRL, P0, w)
    assert static.ok and static.verdicts["theorem1"] is None
    with pytest.raises(jf.ParameterError, match="theorem1_min_fraction"):
        jf.stability_report(CTRL, P0, w, forces=(), theorem1_min_fraction=1.5)


def test_theorem1_not_applicable_without_smc():
    c = jf.controller("pid_dob")
    p = c.default_params()
    w = jf.world()
    rep = jf.stability_report(c, p, w, jf.simulate(c, p, w, jf.sinusoid(0.5), n_steps=200), forces=(0.1,))
    assert rep.verdicts["theorem1"] is None and rep.verdicts["property1"] is None
    assert rep.ok == (rep.loop_radius[0.1] < 1.0)


def test_sampled_loop_detects_delay_instability():
    """Gains that are Hurwitz in continuous time but too aggressive for the sampled loop with delay."""
    hot = P0.replace(gains=P0.gains.replace(mu=200.0))
    assert jf.hurwitz(hot.gains)
    rep = jf.stability_report(CTRL, hot, jf.world(), forces=(0.1,))
    assert rep.hurwitz and not rep.discrete_stable and not rep.ok
    assert rep.verdicts["sampled_loop"] is False and "sampled_loop" in rep.failed
    assert "[FAIL] sampled closed loop" in rep.table()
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
