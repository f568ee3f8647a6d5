"""The per-scenario certificate in tuning: radii on every scenario world, the barrier term of the
objective (value and gradient), and the acceptance guard that refuses a point uncertified on one world."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce
from jaxforce import ParameterError
from tuning import certify as cert
from tuning import config as tconfig
from tuning import pipeline

TINY = "tuning/configs/tiny.toml"


def _setup(**objective):
    cfg = tconfig.load(TINY, {"objective": objective} if objective else None)
    return pipeline.setup(cfg)


@pytest.fixture(scope="module")
def tiny():
    return _setup()


def test_scenario_radii_are_the_loop_radius_of_each_distinct_world(tiny):
    s = tiny
    p = cert.exact(s.params0)
    rec = cert.scenario_radii(s.train_obj, p, s.train)
    # 2 frequencies x 2 seeds on one membrane: one world, the preset's
    assert len(rec["radius"]) == 1 and s.train.size == 4
    w = s.train_obj.world.replace(membrane=jaxforce.membrane("single_layer"))
    ref = [float(jaxforce.loop_radius(s.ctrl, p, w, F0)) for F0 in rec["forces"]]
    np.testing.assert_allclose(rec["radius"][0], ref, rtol=1e-12)
    assert rec["max"] == pytest.approx(max(ref), rel=1e-12)


def test_barrier_adds_its_value_and_exact_gradient(tiny):
    from tuning.objective import distinct_worlds
    from tuning.optimize import Tuner

    s = tiny
    on = dataclasses.replace(s.train_obj, cfg=dataclasses.replace(s.train_obj.cfg, w_radius=3.0, radius_width=0.05),
                             radius_max=0.9)
    off = s.train_obj
    z = s.reparam.init()
    b = 1e-6
    # one linearisation per distinct world (4 scenarios, one world) ...
    rows = distinct_worlds(s.train)
    assert rows == (0,)
    once = dataclasses.replace(on, barrier_rows=rows)
    barrier = lambda z_: once.barrier(once.params_at(z_, b), s.train)
    val, grad = jax.jit(jax.value_and_grad(barrier))(z)  # one compile for both (eager: two, ~2x the time)
    assert float(val) > 0
    # the certificate linearises the u_F part (eq. 13): the feedback gains move it, the learning and
    # adaptive laws' parameters (frozen in the linearisation) do not
    for k, v in grad.items():
        assert (np.any(np.asarray(v) != 0) if k.startswith("gains.") else np.all(np.asarray(v) == 0)), k
    # ... gives what the objective that linearises every scenario adds to the loss and, in forward mode
    # (the tuner's for a few gains; reverse mode equals it: test_tuning.py), to its gradient
    l1, _, g1 = jax.jit(lambda z_: on.loss_and_grad(z_, s.train, b, 0.0, forward=True))(z)
    l0, _, g0 = jax.jit(lambda z_: off.loss_and_grad(z_, s.train, b, 0.0, forward=True))(z)
    np.testing.assert_allclose(l1 - l0, val, rtol=1e-10)
    for k in z:
        np.testing.assert_allclose(np.asarray(g1[k]) - np.asarray(g0[k]), np.asarray(grad[k]), rtol=1e-7, atol=1e-12)
    # the tuner sets the rows itself when every step's batch is the whole training set
    assert Tuner(on, s.train, s.cfg.optimizer, 0).obj.barrier_rows == rows
    assert Tuner(off, s.train, s.cfg.optimizer, 0).obj.barrier_rows is None  # no barrier: nothing to do


def test_guard_refuses_a_point_uncertified_on_one_training_world():
    # The defaults are certified on the nominal world but not on every highly damped membrane
    # (docs/tuning.md, "Certificate"); the guard must look at the training worlds, not the nominal one alone.
    s = _setup()
    z0 = s.reparam.init()
    p = cert.exact(s.params0)
    assert cert.certified(cert.stability(s.ctrl, p, s.train_obj.world))
    assert s.tuner.violation(z0) == 0
    damped = tconfig.load(TINY, {"train": {"membranes": [], "n_sampled": 12, "membrane_seed": 10, "freqs": [0.5],
                                           "seeds": [0]}})
    sd = pipeline.setup(damped)
    rec = cert.scenario_radii(sd.train_obj, p, sd.train)
    assert rec["max"] > 1.0, rec["max"]  # at least one world of the sample is unstable for the defaults
    assert sd.tuner.violation(z0) == pytest.approx(rec["max"] - 1.0)
    assert not cert.certified(cert.stability(sd.ctrl, p, sd.train_obj.world), 1.0, [rec])


def test_certified_reads_every_record_and_the_certificate_verdicts():
    verdicts = {"property1": True, "lyapunov": True, "euler": True, "sampled_loop": True, "theorem1": None}
    ok = {"verdicts": verdicts, "loop_radius": {"0.1": 0.9}}
    assert cert.certified(ok, 1.0, [{"max": 0.99}, {"max": 0.5}]) and cert.violation(ok, 1.0, [{"max": 0.99}]) == 0
    assert not cert.certified(ok, 1.0, [{"max": 0.99}, {"max": 1.01}])
    assert cert.violation(ok, 1.0, [{"max": 0.99}, {"max": 1.01}]) == pytest.approx(0.01)
    assert not cert.certified(ok, 0.95, [{"max": 0.96}])
    for k in ("property1", "lyapunov", "theorem1"):
        bad = {"verdicts": {**verdicts, k: False}, "loop_radius": {"0.1": 0.9}}
        assert not cert.certified(bad) and cert.violation(bad) == float("inf"), k
    # the Euler radius of the continuous error model is reported, not part of the certificate: the
    # sampled-loop radius of the loop as implemented is its exact discrete-time counterpart
    assert cert.certified({"verdicts": {**verdicts, "euler": False}, "loop_radius": {"0.1": 0.9}})


@pytest.mark.parametrize("over, msg", [
    ({"w_radius": -1.0}, "objective.w_radius = -1.0"),
    ({"radius_width": 0.0}, "objective.radius_width = 0.0"),
    ({"radius_forces": []}, "objective.radius_forces = ()"),
    ({"radius_forces": [0.1, 20.0]}, "objective.radius_forces: 20.0"),
])
def test_barrier_config_errors(over, msg):
    with pytest.raises(ParameterError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        tconfig.load(TINY, {"objective": over})


def test_deflate_drops_unread_states_and_keeps_the_rest():
    # a stable 2x2 loop, a constant state and an integrator of the loop's first state that feeds nothing back
    A = np.array([[0.5, 0.2], [-0.1, 0.8]])
    J = np.zeros((4, 4))
    J[:2, :2] = A
    J[2, 2] = 1.0  # constant
    J[3, 0], J[3, 3] = 0.001, 1.0  # unread integrator: column 3 is the identity column
    r = float(jaxforce.analysis.certificate.spectral_radius(jaxforce.analysis.certificate.deflate(jnp.asarray(J))))
    assert r == pytest.approx(np.max(np.abs(np.linalg.eigvals(A))), rel=1e-12)
    # ... and MFITSMC's unused error integral no longer pins its radius at exactly 1
    ctrl = jaxforce.controller("mfitsmc")
    rad = float(jaxforce.loop_radius(ctrl, ctrl.default_params(), jaxforce.world("default"), 0.1))
    assert rad < 1.0
