"""Tests of the gradient tuner (tuning/): reparametrisation, config errors, gradient check, tuning, resume,
non-finite steps. Short horizons and few scenarios; the long studies are marked slow."""

from __future__ import annotations

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce
from jaxforce import ParameterError
from tuning import config as tconfig
from tuning import gradcheck
from tuning.objective import build_scenarios, make_objective
from tuning.optimize import Tuner, load_checkpoint
from tuning.reparam import Reparam

from ..helpers import assert_tree_allclose

TINY = "tuning/configs/tiny.toml"
GAINS = ["gains.mu", "gains.alpha", "gains.beta", "rbf.kappa", "smc.rho", "smc.theta"]


def _cfg(**over):
    base = {
        "tune": {"params": GAINS},
        "train": {"freqs": [0.5, 1.0], "duration": 0.5, "seeds": [0, 1]},
        "heldout": {"freqs": [1.0], "duration": 0.5, "membranes": ["two_layer"], "n_sampled": 0, "seeds": [100]},
        "optimizer": {"iterations": 6, "lr": 0.1, "eval_every": 0},
        "baseline": {"method": "none"},
    }
    for k, v in over.items():
        base.setdefault(k, {}).update(v) if isinstance(v, dict) else base.__setitem__(k, v)
    return tconfig.from_dict(base)


def _hurwitz():
    fn = getattr(jaxforce, "hurwitz", None)
    if fn is None:  # before the lead exports it
        import importlib

        fn = importlib.import_module("jaxforce.analysis.stability").hurwitz
    return fn


# -- reparametrisation ---------------------------------------------------------------
def test_reparam_always_hurwitz():
    import types

    p = jaxforce.controller("proposed").default_params()
    rp = Reparam.build(p, GAINS)
    rng = np.random.default_rng(0)
    for _ in range(500):
        z = {k: jnp.asarray(rng.normal(0, 5.0)) for k in rp.names}
        v = {k: float(a) for k, a in rp.values(z).items()}
        g = types.SimpleNamespace(mu=v["gains.mu"], alpha=v["gains.alpha"], beta=v["gains.beta"])
        assert g.alpha > 0 and g.beta > 0 and 1 + g.mu > 0, v
        assert _hurwitz()(g)
        assert (1 + g.mu) / g.alpha > 0 and g.beta / g.alpha > 0
        assert v["rbf.kappa"] > 0 and v["smc.rho"] > 0 and v["smc.theta"] > 0
    q = rp.to_params({k: jnp.asarray(0.3) for k in rp.names})  # concrete values pass the range checks
    assert _hurwitz()(q.gains)


def test_reparam_round_trip_and_bounds():
    p = jaxforce.controller("proposed").default_params()
    rp = Reparam.build(p, [{"name": "mu", "lo": 0.0, "hi": 50.0}, {"name": "alpha", "lo": 1e-3, "hi": 0.1},
                           "kappa", "rbf.widths", "rbf.centres"])
    assert rp.names == ["gains.mu", "gains.alpha", "rbf.kappa", "rbf.widths", "rbf.centres"]
    assert [s.transform for s in rp.specs] == ["shifted_log", "log", "log", "log", "identity"]
    q = rp.to_params(rp.init())
    assert_tree_allclose(q, p, rtol=1e-9, atol=1e-12)
    for zz in (-40.0, 40.0):
        q = rp.to_params({**rp.init(), "gains.mu": jnp.asarray(zz), "gains.alpha": jnp.asarray(zz)})
        assert 0.0 <= float(q.gains.mu) <= 50.0 and 1e-3 <= float(q.gains.alpha) <= 0.1


# -- bad input -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "over, match",
    [
        ({"tune": {"params": ["gains.nope"]}}, "no field .nope."),
        ({"tune": {"params": ["gains.mu"], "bounds": {"gains.mu": [5.0, 1.0]}}}, "inverted"),
        ({"tune": {"params": ["gains.alpha"], "bounds": {"gains.alpha": [-1.0, 1.0]}}}, "must be > 0"),
        ({"optimizer": {"lr": 0.0}}, "optimizer.lr"),
        ({"optimizer": {"lr": -1e-3}}, "optimizer.lr"),
        ({"optimizer": {"batch_size": -2}}, "batch_size"),
        ({"optimizer": {"iterations": 0}}, "iterations"),
        ({"optimizer": {"radius_max": 1.5}}, "radius_max"),
        ({"objective": {"aggregate": "median"}}, "aggregate"),
        ({"train": {"membranes": ["three_layer"]}}, "membranes"),
        ({"controller": "nope"}, "unknown"),
        ({"tune": {"params": ["gains.mu"], "bounds": {"rbf.kappa": [1.0, 2.0]}}}, "not in tune.params"),
    ],
)
def test_bad_config_errors(over, match):
    with pytest.raises(ParameterError, match=match):
        _cfg(**over)


def test_gains_the_controller_lacks():
    # The learning controller without SMC still has smc params; a leaf that no controller has is refused.
    with pytest.raises(ParameterError, match="allowed"):
        _cfg(controller="wo_smc", tune={"params": ["gains.kp"]})
    with pytest.raises(ParameterError, match="unknown key"):
        tconfig.from_dict({"tune": {"params": GAINS}, "optimizer": {"learning_rate": 0.1}})


def test_cli_bad_config_exit_code(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[tune]\nparams = ["gains.mu"]\n[optimizer]\nlr = -1.0\n')
    from jaxforce.cli import main

    assert main(["tune", "--config", str(bad)]) == 2
    assert "optimizer.lr" in capsys.readouterr().err


# -- gradient check ------------------------------------------------------------------
def test_gradcheck_default_point():
    cfg = _cfg(train={"freqs": [1.0], "duration": 0.3, "seeds": [0]})
    ctrl, _ = tconfig.start_params(cfg)
    rp = tconfig.build_reparam(cfg)
    obj = make_objective(ctrl, rp, cfg.train, cfg.objective)
    w = obj.world
    smooth = w.replace(plant=w.plant.replace(drive=w.plant.drive.replace(dac_step=0.0)),
                       sensors=w.sensors.replace(encoder_res=0.0))
    sc, _ = build_scenarios(cfg.train)
    res = gradcheck.check(dataclasses.replace(obj, world=smooth), rp.init(), sc, 2e-6, h=1e-4, rtol=1e-3)
    assert res["ok"], gradcheck.table(res)


# -- tuning, resume, non-finite --------------------------------------------------------
@pytest.fixture(scope="module")
def tuner():
    # Fixed noise and the trust-region guard: a short, monotone run on 4 scenarios of 0.5 s.
    cfg = _cfg(optimizer={"lr": 0.2, "resample_noise": False, "guard": True})
    ctrl, p = tconfig.start_params(cfg)
    detuned = p.replace(gains=p.gains.replace(mu=2.0, beta=200.0))
    rp = Reparam.build(detuned, cfg.param_entries())
    obj = make_objective(ctrl, rp, cfg.train, cfg.objective)
    sc, _ = build_scenarios(cfg.train)
    return Tuner(obj, sc, cfg.optimizer, seed=0), rp, obj, sc


def test_tuning_lowers_the_loss(tuner):
    tu, rp, obj, sc = tuner
    st = tu.run(tu.init(rp.init()), progress=False)
    ev = jax.jit(lambda z: obj.loss(z, sc, 0.0)[0])
    before, after = float(ev(rp.init())), float(ev(st.z))
    assert after < 0.9 * before, (before, after)
    assert st.n_skipped == 0
    assert tu.n_traces == 1  # new values never retrace


def test_resume_reproduces_uninterrupted(tuner, tmp_path):
    tu, rp, obj, sc = tuner
    full = tu.run(tu.init(rp.init()), progress=False)
    ck = tmp_path / "checkpoint.npz"
    part = tu.run(tu.init(rp.init()), progress=False, checkpoint_path=ck, every=2, stop_after=3)
    assert part.iteration == 3
    resumed = load_checkpoint(ck, tu, rp.init(), fp="")  # the last checkpoint is at iteration 2
    assert resumed.iteration == 2
    done = tu.run(resumed, progress=False)
    assert_tree_allclose(done.z, full.z, rtol=0, atol=0)
    assert_tree_allclose(done.opt_state, full.opt_state, rtol=0, atol=0)
    strip = lambda h: [{k: v for k, v in r.items() if k != "wall_s"} for r in h]
    assert strip(done.history) == strip(json.loads(json.dumps(full.history)))
    with pytest.raises(ParameterError, match="different config"):
        load_checkpoint(ck, tu, rp.init(), fp="other")


def test_nan_loss_is_skipped_and_counted(tuner, tmp_path):
    tu, rp, obj, sc = tuner
    tu.fault_steps = {1, 2}
    try:
        ck = tmp_path / "checkpoint.npz"
        st = tu.run(tu.init(rp.init()), progress=False, checkpoint_path=ck, every=3, stop_after=3)
    finally:
        tu.fault_steps = set()
    assert st.n_skipped == 2
    h = st.history
    assert [r["skipped"] for r in h] == [False, True, True]
    assert h[1]["loss"] is None
    # a skipped step leaves z unchanged
    z1 = tu.run(tu.init(rp.init()), progress=False, stop_after=1).z
    assert_tree_allclose(st.z, z1, rtol=0, atol=0)
    back = load_checkpoint(ck, tu, rp.init(), fp="")
    assert back.n_skipped == 2
    assert all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree_util.tree_leaves((back.z, back.opt_state)))
    assert math.isfinite(back.best_loss)


# -- randomised smoothing ----------------------------------------------------------------
@pytest.mark.slow  # four gradient programs; the estimators' tests cover smoothing on closed-form problems
def test_smoothing_offsets_shift_each_scenario():
    cfg = _cfg(train={"freqs": [0.5, 1.0], "duration": 0.2, "seeds": [0]})
    ctrl, _ = tconfig.start_params(cfg)
    rp = tconfig.build_reparam(cfg)
    obj = make_objective(ctrl, rp, cfg.train, cfg.objective)
    sc, _ = build_scenarios(cfg.train)
    z = {k: jnp.asarray(v) for k, v in rp.init().items()}
    n = sc.size
    zeros = {k: jnp.zeros((n,) + v.shape) for k, v in z.items()}
    plain = obj.loss_and_grad(z, sc, 2e-6, 0.0)
    assert_tree_allclose(obj.loss_and_grad(z, sc, 2e-6, 0.0, zeros), plain, rtol=1e-12, atol=0)
    # the same offset for every scenario is a shift of z
    d = {k: 0.1 * (i + 1) * jnp.ones_like(v) for i, (k, v) in enumerate(sorted(z.items()))}
    same = {k: jnp.broadcast_to(v, (n,) + v.shape) for k, v in d.items()}
    shifted = {k: z[k] + d[k] for k in z}
    assert_tree_allclose(obj.loss_and_grad(z, sc, 2e-6, 0.0, same), obj.loss_and_grad(shifted, sc, 2e-6, 0.0),
                         rtol=1e-10, atol=0)
    assert float(obj.loss(z, sc, 2e-6, same)[0]) == pytest.approx(float(obj.loss(shifted, sc, 2e-6)[0]), rel=1e-12)
    # offsets: one independent N(0, sigma^2) draw per scenario and leaf
    from tuning.objective import smoothing_offsets

    off = smoothing_offsets(jax.random.PRNGKey(0), {"a": jnp.zeros(()), "b": jnp.zeros((3,))}, 4000, 0.3)
    assert off["a"].shape == (4000,) and off["b"].shape == (4000, 3)
    assert float(jnp.std(off["b"])) == pytest.approx(0.3, rel=0.05)
    assert abs(float(jnp.mean(off["a"]))) < 0.03


def test_smoothed_tuner_runs_records_sigma_and_resumes(tuner, tmp_path):
    _, rp, obj, sc = tuner
    cfg = dataclasses.replace(tuner[0].cfg, smoothing_start=0.2, smoothing_end=0.0, iterations=3)
    tu = Tuner(obj, sc, cfg, seed=0)
    st = tu.run(tu.init(rp.init()), progress=False)
    assert [r["smoothing"] for r in st.history] == pytest.approx([0.2, 0.1, 0.0])
    assert tu.n_traces == 1  # sigma = 0 at the end passes zero offsets: no retrace
    assert st.n_skipped == 0
    # the offsets come from the checkpointed key: an interrupted run resumes to the same point
    ck = tmp_path / "checkpoint.npz"
    tu.run(tu.init(rp.init()), progress=False, checkpoint_path=ck, every=1, stop_after=2)
    done = tu.run(load_checkpoint(ck, tu, rp.init(), fp=""), progress=False)
    assert_tree_allclose(done.z, st.z, rtol=0, atol=0)


def test_probe_tiny(tmp_path, capsys):
    from tuning import probe

    assert probe.main(["--config", TINY, "--steps", "0.5", "--quiet", "--out", str(tmp_path)]) == 0
    before = (tmp_path / "probe.json").read_text()
    capsys.readouterr()
    # another probe into the same folder is refused before it runs, and the first one's file stays
    assert probe.main(["--config", TINY, "--steps", "0.25", "--quiet", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "another study" in err and "--force" in err, err
    assert (tmp_path / "probe.json").read_text() == before
    res = json.loads(before)
    assert {r["param"] for r in res["rows"]} == set(GAINS)
    for r in res["rows"]:
        assert set(r["values"]) == {"-0.5", "+0.5"} and all(math.isfinite(v) for v in r["values"].values())
        lo, hi = r["values"]["-0.5"], r["values"]["+0.5"]
        assert r["local_max_at_steps"] == ([0.5] if (lo < res["start"] and hi < res["start"]) else [])
    assert res["manifest"]["seed"] == 0 and res["manifest"]["config"]["steps"] == [0.5]


def test_probe_start_file_moves_the_probed_point(tmp_path, capsys):
    from tuning import probe

    ctrl = jaxforce.controller("proposed")
    p0 = ctrl.default_params()
    start = tmp_path / "start.json"
    jaxforce.io.save_params(start, "proposed", p0.replace(gains=p0.gains.replace(mu=2.0 * p0.gains.mu)))
    base, moved = tmp_path / "base", tmp_path / "moved"
    assert probe.main(["--config", TINY, "--steps", "0.5", "--quiet", "--out", str(base)]) == 0
    assert probe.main(["--config", TINY, "--steps", "0.5", "--quiet", "--out", str(moved), "--start", str(start)]) == 0
    a, b = (json.loads((d / "probe.json").read_text()) for d in (base, moved))
    assert b["start"] != a["start"] and b["manifest"]["config"]["start_params"] == str(start)
    assert "start_params" not in a["manifest"]["config"]  # a probe of the config's own start keeps its record
    assert f"--start {start}" in (moved / "probe.md").read_text()
    capsys.readouterr()
    # a missing file: one line, exit 2, no folder
    assert probe.main(["--config", TINY, "--start", str(tmp_path / "no.json"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--start" in err and "no.json" in err, err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("step", ["0", "-0.5", "nan", "inf", "1e300"])
def test_probe_refuses_non_positive_or_non_finite_steps(tmp_path, capsys, step):
    from tuning import probe

    out = tmp_path / "probe"
    assert probe.main(["--config", TINY, "--steps", "0.25", step, "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--steps" in err and "(0, 10]" in err, err
    assert not out.exists()


def test_probe_help_gives_units_and_defaults(capsys):
    from tuning import probe

    with pytest.raises(SystemExit):
        probe.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "log-gain units" in text and "(default 0.25 0.5)" in text
    assert "tuning config (TOML)" in text and "no progress bar" in text


@pytest.mark.slow
def test_cli_tiny_end_to_end(tmp_path):
    from jaxforce.cli import main

    out = tmp_path / "tiny"
    assert main(["tune", "--config", TINY, "--out", str(out), "--quiet"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["certification"]["tuned"]["stability"]["ok"]
    name, params = jaxforce.io.load_params(out / "best_params.json")
    assert name == "proposed" and float(params.smc.boundary) == 0.0
    for f in ("report.md", "loss.png", "comparison.png", "before_after.png", "checkpoint.npz"):
        assert (out / f).exists()


@pytest.mark.slow
def test_cli_resume_end_to_end(tmp_path):
    from jaxforce.cli import main

    a, b = tmp_path / "a", tmp_path / "b"
    args = ["tune", "--config", TINY, "--quiet", "--no-baseline"]
    assert main(args + ["--out", str(a)]) == 0
    assert main(args + ["--out", str(b), "--stop-after", "3"]) == 0
    assert main(args + ["--out", str(b), "--resume"]) == 0
    pa = json.loads((a / "best_params.json").read_text())["params"]
    pb = json.loads((b / "best_params.json").read_text())["params"]
    assert pa == pb


@pytest.mark.slow
def test_check_grad_cli():
    from jaxforce.cli import main

    assert main(["tune", "--config", TINY, "--check-grad"]) == 0


# -- the baselines' gains go through the same generic path mapping -------------------------
def test_baseline_controllers_reparam():
    names = jaxforce.controller_names()
    if "mfitsmc" in names:
        cfg = _cfg(controller="mfitsmc", tune={"params": ["k1", "k2", "K1", "filters.fc_F"]})
        rp = tconfig.build_reparam(cfg)
        assert rp.names == ["k1", "k2", "K1", "filters.fc_F"]
        assert all(s.transform == "log" for s in rp.specs)
        with pytest.raises(ParameterError, match="unknown parameter"):
            _cfg(controller="mfitsmc", tune={"params": ["gains.mu"]})
    if "pid_dob" not in names:
        pytest.skip("pid_dob not registered")
    cfg = _cfg(controller="pid_dob", tune={"params": ["kp", "ki", "kd"]},
               train={"freqs": [1.0], "duration": 0.3, "seeds": [0]},
               optimizer={"iterations": 2, "resample_noise": False})
    ctrl, p = tconfig.start_params(cfg)
    rp = tconfig.build_reparam(cfg)
    obj = make_objective(ctrl, rp, cfg.train, cfg.objective)
    sc, _ = build_scenarios(cfg.train)
    tu = Tuner(obj, sc, cfg.optimizer, seed=0)
    st = tu.run(tu.init(rp.init()), progress=False)
    assert st.n_skipped == 0 and all(math.isfinite(r["loss"]) for r in st.history)
    q = rp.to_params(st.z)
    assert float(q.kp) > 0 and float(q.ki) > 0 and float(q.kd) > 0


def test_report_quotes_the_tuners_own_gradient_cost(tmp_path):
    # The report quotes the row of the mode the tuner differentiates in, not the fastest mode.
    from tuning import pipeline

    rows = [{"method": "forward", "ratio_to_forward": 1.0}, {"method": pipeline.FORWARD_GRADIENT, "ratio_to_forward": 4.0},
            {"method": pipeline.REVERSE_GRADIENT, "ratio_to_forward": 6.0}]
    p = tmp_path / "bench.json"
    p.write_text(json.dumps({"rows": rows, "best_ratio": 4.0}))
    assert pipeline.measured_grad_cost_ratio(str(p)) == 6.0
    assert pipeline.measured_grad_cost_ratio(str(p), pipeline.FORWARD_GRADIENT) == 4.0
    p.write_text(json.dumps({"best_ratio": 3.5}))  # an older file without rows
    assert pipeline.measured_grad_cost_ratio(str(p)) == 3.5
    assert pipeline.measured_grad_cost_ratio(str(tmp_path / "missing.json")) is None


def test_forward_and_reverse_mode_give_the_same_steps(tuner):
    # grad_mode only changes how the gradient is computed: same loss, gradient (to rounding) and path.
    from tuning.objective import value_and_grad

    tu, rp, obj, sc = tuner
    z = {k: jnp.asarray(v) for k, v in rp.init().items()}
    f = lambda z_: obj.loss(z_, sc, 2e-6)
    (lr, _), gr = jax.jit(value_and_grad(f))(z)
    (lf, _), gf = jax.jit(value_and_grad(f, forward=True))(z)
    assert float(lf) == pytest.approx(float(lr), rel=1e-12)
    assert_tree_allclose(gf, gr, rtol=1e-9, atol=1e-12)
    assert tconfig.uses_forward_mode(tu.cfg, 6) and not tconfig.uses_forward_mode(tu.cfg, 200)
    with pytest.raises(ParameterError, match="grad_mode"):
        dataclasses.replace(tu.cfg, grad_mode="sideways").check()


@pytest.mark.slow  # two more gradient programs and two tuners
def test_forward_and_reverse_mode_give_the_same_tuner_path(tuner):
    # ... and the same per-scenario (clipped) gradients and tuner path
    tu, rp, obj, sc = tuner
    z = {k: jnp.asarray(v) for k, v in rp.init().items()}
    zeros = {k: jnp.zeros((sc.size,) + v.shape) for k, v in z.items()}
    assert_tree_allclose(obj.loss_and_grad(z, sc, 2e-6, 0.5, zeros, forward=True), obj.loss_and_grad(z, sc, 2e-6, 0.5, zeros),
                         rtol=1e-9, atol=1e-12)
    runs = {}
    for mode in ("forward", "reverse"):
        t = Tuner(obj, sc, dataclasses.replace(tu.cfg, grad_mode=mode, iterations=3), seed=0)
        runs[mode] = t.run(t.init(rp.init()), progress=False)
    assert_tree_allclose(runs["forward"].z, runs["reverse"].z, rtol=1e-9, atol=1e-12)


def test_hinge_transform_is_a_pass_count_surrogate():
    import jax.numpy as jnp

    from jaxforce import ParameterError
    from tuning.config import ObjectiveConfig
    from tuning.objective import Objective

    obj = Objective(None, None, None, ObjectiveConfig(transform="hinge", hinge_mN=18.0), 1)
    J = jnp.asarray([5.0, 18.0, 19.0, 300.0])  # mN: passing, at the hinge, just over, a limit cycle
    np.testing.assert_allclose(obj.scenario_loss(J), [0.0, 0.0, np.log(2.0), np.log(283.0)], rtol=1e-14)
    with pytest.raises(ParameterError, match="objective.hinge_mN = -1.0 must be a number > 0"):
        ObjectiveConfig(transform="hinge", hinge_mN=-1.0).check()
    with pytest.raises(ParameterError, match="transform"):
        ObjectiveConfig(transform="hinges").check()
