"""Status detectors: each flags the run it is meant for, at about the right step, and only that run."""

import dataclasses

import jax
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.simulate import (
    CONTACT_LOST, LARGE_ERROR, LIMIT_CYCLE, NONFINITE, BOUND, OK, SATURATED, STATUS_NAMES, StatusThresholds,
    diagnosed, is_diagnosed, is_diverged,
)
from jaxforce.analysis.status import THRESHOLD_FIELDS, parse_items, thresholds_from

CTRL = jf.controller("proposed")
P0 = CTRL.default_params()
W0 = jf.world()
N = 1500
TH = StatusThresholds(cycle_window=0.5)  # three blocks in a 1.5 s run
OPT = jf.SimOptions(record=True, status=TH)


def _sim(params=P0, world=W0, ref=jf.sinusoid(0.5), **kw):
    return jf.simulate(CTRL, params, world, ref, jax.random.PRNGKey(0), n_steps=N, options=OPT, **kw)


def _gains(**g):
    return P0.replace(gains=P0.gains.replace(**g))


def test_default_run_is_ok():
    r = _sim()
    assert int(r.status.code) == OK and int(r.status.step) == -1
    d = r.diagnosis
    assert not any(bool(getattr(d, f)) for f in ("limit_cycle", "contact_lost", "saturated", "large_error"))


def test_limit_cycle_flagged_where_the_oscillation_starts():
    """A step to 0.2 N at 0.6 s into gains that the delay makes oscillate (mu = 50, Hurwitz):
    nothing happens before the step, a sustained oscillation after it."""
    step = jf.Reference(kind="step", peak=0.2, t0=0.6)
    r = _sim(_gains(mu=50.0), ref=step)
    code, k = int(r.status.code), int(r.status.step)
    assert code == LIMIT_CYCLE, STATUS_NAMES[code]
    assert 600 <= k <= 650  # the step is at k = 600
    e = np.asarray(r.traj.F_d - r.traj.F)
    band = TH.cycle_band * 0.2
    assert np.all(np.abs(e[:600]) < band)  # no oscillation before the step
    late = e[1000:]  # the final block oscillates across the band
    swings = np.count_nonzero(np.diff(np.sign(late[np.abs(late) >= band])) != 0)
    assert swings >= TH.cycle_rate * TH.cycle_window
    # the default gains settle after the same step
    assert int(_sim(ref=step).status.code) == OK


def test_contact_lost_when_the_needle_leaves_the_tissue():
    """A reversed integral action (beta < 0, allowed on purpose) pulls the needle out of the tissue."""
    r = _sim(_gains(beta=-1000.0), allow_unstable=True)
    assert int(r.status.code) == CONTACT_LOST
    F, F_d = np.asarray(r.traj.F), np.asarray(r.traj.F_d)
    out = (F <= 0) & (F_d > TH.contact_force * F_d.max())
    k = int(r.status.step)
    n = int(round(TH.contact_time / W0.Ts))
    assert np.all(out[k:k + n + 1]) and (k == 0 or not out[k - 1])  # a stretch of no contact starts at k
    assert float(np.asarray(r.traj.x)[-1]) < 0.0  # and the needle ends outside the tissue
    assert bool(r.diagnosis.contact_lost) and int(r.diagnosis.contact_lost_step) == k


def test_contact_lost_needs_a_long_stretch():
    """An approach from 0.2 mm out of contact (12 steps without force) is not contact loss."""
    r = _sim(ref=jf.sinusoid(0.5, offset=0.05), x0=-2e-4)
    assert int(r.status.code) == OK and np.asarray(r.traj.F)[0] == 0.0


def test_saturated_drive():
    w = W0.replace(plant=W0.plant.replace(drive=W0.plant.drive.replace(u_max=1.0)))
    r = _sim(world=w)
    assert int(r.status.code) == SATURATED
    u = np.abs(np.asarray(r.traj.u_applied))
    sat = u >= 1.0
    assert sat.mean() > TH.saturation_share
    assert int(r.status.step) == int(np.argmax(sat))
    np.testing.assert_allclose(float(r.diagnosis.saturated_share), sat.mean(), rtol=1e-12)
    assert float(_sim().diagnosis.saturated_share) == 0.0


def test_no_false_ok_large_error():
    """An impact from 2 mm out overshoots beyond the reference's peak: never plain ok."""
    r = jf.simulate(CTRL, P0, W0, jf.sinusoid(0.5, offset=0.05), x0=-2e-3, n_steps=N, options=OPT)
    m = jf.metrics(r)
    scale = float(np.max(np.asarray(r.traj.F_d)))
    assert float(m.maxae) > scale
    assert int(r.status.code) == LARGE_ERROR
    e = np.abs(np.asarray(r.traj.F_d - r.traj.F))
    assert int(r.status.step) == int(np.argmax(e > scale))
    # a looser threshold accepts it
    loose = jf.SimOptions(record=False, status=StatusThresholds(cycle_window=0.5, large_error=3.0))
    r2 = jf.simulate(CTRL, P0, W0, jf.sinusoid(0.5, offset=0.05), x0=-2e-3, n_steps=N, options=loose)
    assert int(r2.status.code) == OK


def test_statuses_without_trajectory_and_under_vmap():
    """record=False gives the same statuses; a batch mixes ok, diagnosed and diverged runs."""
    opt = jf.SimOptions(record=False, status=TH)
    mus = np.array([10.0, 50.0, 1000.0])
    u_max = np.array([10.0, 10.0, 1e9])  # without saturation the last one grows without bound
    step = jf.Reference(kind="step", peak=0.2, t0=0.6)
    world = lambda um: W0.replace(plant=W0.plant.replace(drive=W0.plant.drive.replace(u_max=um)))
    r = jax.vmap(lambda mu, um: jf.simulate(CTRL, _gains(mu=mu), world(um), step, n_steps=N, options=opt))(mus, u_max)
    code = np.asarray(r.status.code)
    assert code[0] == OK and code[1] == LIMIT_CYCLE and code[2] in (NONFINITE, BOUND)
    np.testing.assert_array_equal(is_diverged(code), [False, False, True])
    np.testing.assert_array_equal(is_diagnosed(code), [False, True, False])
    assert [i for i, _, _ in jf.diverged(r.status)] == [(2,)]
    assert [(i, name) for i, _, name in diagnosed(r.status)] == [((1,), "limit_cycle")]
    jf.raise_if_diverged(jax.tree_util.tree_map(lambda a: a[:2], r.status))  # diagnoses are not divergence


def test_status_names_cover_every_code():
    assert set(STATUS_NAMES) == set(range(7))
    assert all(bool(is_diverged(c)) != bool(is_diagnosed(c)) for c in range(1, 7))
    assert not is_diverged(OK) and not is_diagnosed(OK)


@pytest.mark.parametrize("kw,field", [
    (dict(cycle_band=-0.1), "cycle_band"),
    (dict(cycle_band=2.0), "cycle_band"),  # swapped: band above the large-error threshold
    (dict(large_error=0.05, cycle_band=0.1), "cycle_band"),
    (dict(contact_time=-1.0), "contact_time"),
    (dict(saturation_share=1.5), "saturation_share"),
    (dict(contact_force=1.0), "contact_force"),
    (dict(cycle_window=0.0), "cycle_window"),
    (dict(cycle_rate=-3.0), "cycle_rate"),
])
def test_bad_thresholds_raise(kw, field):
    with pytest.raises(jf.ParameterError, match=rf"StatusThresholds\.{field} = .* allowed range"):
        StatusThresholds(**kw)
    hash(StatusThresholds())  # static under jit


def test_thresholds_from_flags_and_tables():
    # --status KEY=VALUE flags and TOML [status] tables give the same StatusThresholds; unset fields keep defaults
    th = thresholds_from(parse_items(["cycle_band=0.05", "saturation_share = 0.2"]))
    assert th == StatusThresholds(cycle_band=0.05, saturation_share=0.2)
    assert thresholds_from({"contact_time": 1}) == StatusThresholds(contact_time=1.0)
    assert thresholds_from({}) == StatusThresholds()
    assert list(THRESHOLD_FIELDS) == [f.name for f in dataclasses.fields(StatusThresholds)]


@pytest.mark.parametrize("items,match", [
    (["band=0.1"], r"--status 'band=0.1': expected KEY=VALUE with KEY one of \['cycle_window', 'cycle_band'"),
    (["cycle_band"], r"--status 'cycle_band': expected KEY=VALUE"),
    (["cycle_band=wide"], r"--status cycle_band = 'wide' is not a float"),
    (["cycle_band=nan"], r"s.toml: \[status\].cycle_band = nan must be a finite number"),
    (["cycle_band=-0.1"], r"StatusThresholds.cycle_band = -0.1 is outside the allowed range"),
    (["large_error=0.05", "cycle_band=0.1"], r"cycle_band = 0.1 is above StatusThresholds.large_error = 0.05 \(swapped"),
])
def test_bad_threshold_flags_name_the_field(items, match):
    with pytest.raises(jf.ParameterError, match=match):
        thresholds_from(parse_items(items), "s.toml: [status]")


def test_bad_threshold_tables_name_the_field():
    with pytest.raises(jf.ParameterError, match=r"s.toml: \[status\].cycle_rate = True must be a finite number"):
        thresholds_from({"cycle_rate": True}, "s.toml: [status]")
    with pytest.raises(jf.ParameterError, match=r"must be a table of status thresholds"):
        thresholds_from(3, "s.toml: [status]")
