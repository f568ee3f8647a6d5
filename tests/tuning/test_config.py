"""Config checks of the user audit: array and non-numeric bounds, lists given as strings, pycma's popsize,
the baseline budget where no baseline runs, untunable leaves, RBF centres' bounds, tune_batched's own
check, unknown estimators; and the report's wording on what each verdict checked (float64 and float32)."""

from __future__ import annotations

import copy
import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest

from jaxforce import ParameterError
from tuning import config as tconfig

from .fakes import config_data

def _data(**over):
    return config_data(**over)


def _main(argv):
    from jaxforce.cli.main import main

    return main(argv)


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


# -- 1: bounds ---------------------------------------------------------------------------------------------
def test_array_bounds_bound_each_element():
    lo, hi = [1e-4, 1e-3, 0.5], [1e-2, 1e-2, 2.0]  # rbf.scale is (3,): [5e-4, 2e-3, 1]
    cfg = tconfig.from_dict(_data(tune={"params": ["rbf.scale"], "bounds": {"rbf.scale": [lo, hi]}}))
    rp = tconfig.build_reparam(cfg)
    assert rp.specs[0].lo == tuple(lo) and rp.specs[0].hi == tuple(hi)
    for zz in (-40.0, 40.0):
        v = np.asarray(rp.values({"rbf.scale": jnp.full((3,), zz)})["rbf.scale"])
        np.testing.assert_allclose(v, lo if zz < 0 else hi, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(rp.to_params(rp.init()).rbf.scale), [5e-4, 2e-3, 1.0], rtol=1e-9)


@pytest.mark.parametrize("bound, words", [
    ('"rbf.scale" = [[1e-4, 1e-4], [1e-2, 1e-2]]', ["tune.bounds.rbf.scale", "shape (2,)", "shape (3,)"]),
    ('"rbf.scale" = [[[1e-4, 1e-4]], [1e-2, 1e-2]]', ["tune.bounds.rbf.scale", "shape (1, 2)", "shape (3,)"]),
    ('"gains.alpha" = ["a", 0.1]', ["tune.bounds.gains.alpha", "lo = 'a'", "allowed: a finite number"]),
    ('"gains.alpha" = [1e-3, [0.1, "b"]]', ["tune.bounds.gains.alpha", "hi = [0.1, 'b']", "allowed"]),
])
def test_bad_bounds_are_one_line_errors(bound, words, tmp_path, capsys):
    path = tmp_path / "b.toml"
    name = bound.split('"')[1]
    path.write_text(f'[tune]\nparams = ["{name}"]\n[tune.bounds]\n{bound}\n[baseline]\nmethod = "none"\n')
    out = tmp_path / "never"
    assert _main(["tune", "--config", str(path), "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert all(w in line for w in words), line
    assert not out.exists()


# -- 2: pycma's population ---------------------------------------------------------------------------------
def test_cmaes_popsize_one_is_refused():
    with pytest.raises(ParameterError, match=r"baseline.popsize = 1 .*allowed: 0 .*or an integer >= 2"):
        tconfig.from_dict(_data(baseline={"method": "cmaes", "popsize": 1, "budget": 100}))
    assert tconfig.from_dict(_data(baseline={"method": "cmaes", "popsize": 2, "budget": 100})).baseline.popsize == 2


# -- 3: the baseline budget where no baseline runs ----------------------------------------------------------
def test_per_scenario_run_skips_the_baseline_budget_check(tmp_path, capsys, monkeypatch):
    from tuning import pipeline

    path = tmp_path / "c.toml"
    path.write_text('[tune]\nparams = ["gains.mu"]\n[train]\nfreqs = [1.0]\nseeds = [0]\n'
                    '[optimizer]\niterations = 1\n[baseline]\nbudget = 3\n')
    seen = []
    monkeypatch.setattr(pipeline, "run_per_scenario",
                        lambda cfg, out, **kw: seen.append(cfg) or {"rows": [], "timing_s": 0.0})
    assert _main(["tune", "--config", str(path), "--per-scenario", "membrane", "--out", str(tmp_path / "o")]) == 0
    assert len(seen) == 1 and seen[0].baseline.budget == 3
    capsys.readouterr()
    assert _main(["tune", "--config", str(path), "--out", str(tmp_path / "o2")]) == 2  # a run with a baseline
    assert "baseline.budget = 3" in _one_line(capsys)


# -- 4: a string where a list is required -------------------------------------------------------------------
@pytest.mark.parametrize("table, key, value", [
    ("tune", "params", "gains.mu"),
    ("tune", "rbf_box", "box"),
    ("train", "freqs", "1.0"),
    ("train", "membranes", "single_layer"),
    ("train", "seeds", "0"),
    ("heldout", "b_scale", "1.0"),
    ("heldout", "m_scale", 1.0),
    ("optimizer", "inject_nan_at", "3"),
])
def test_a_string_or_scalar_where_a_list_is_required_is_refused(table, key, value):
    with pytest.raises(ParameterError, match=rf"^{table}.{key} = {value!r} must be a list"):
        tconfig.from_dict(_data(**{table: {key: value}}))


def test_params_as_a_string_is_one_line_naming_the_field(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('[tune]\nparams = "gains.mu"\n')
    assert _main(["tune", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    line = _one_line(capsys)
    assert "tune.params = 'gains.mu' must be a list" in line and "'g'" not in line


# -- 5: a leaf the tuner overwrites -------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["smc.boundary", "boundary"])
def test_smc_boundary_cannot_be_tuned(name):
    with pytest.raises(ParameterError, match=r"'smc.boundary' cannot be tuned: the tuner overwrites it every step"):
        tconfig.from_dict(_data(tune={"params": ["gains.mu", name]}))


@pytest.mark.parametrize("params", [["gains.mu", "kappa", "mu"], ["rbf.kappa", "kappa"]])
def test_a_parameter_named_twice_is_refused(params):
    with pytest.raises(ParameterError, match=r"tune: parameter '(gains.mu|rbf.kappa)' is listed twice"):
        tconfig.from_dict(_data(tune={"params": params}))


# -- 10: bounds of tuned RBF centres ------------------------------------------------------------------------
def test_centre_bounds_must_lie_in_the_rbf_box():
    wide = {"params": ["rbf.centres"], "bounds": {"rbf.centres": [-1.0, 1.5]}}  # box lo_x = -0.5
    with pytest.raises(ParameterError, match=r"tune.bounds.rbf.centres lets centre 0 leave the RBF input box"):
        tconfig.from_dict(_data(tune=wide))
    inside = {"params": ["rbf.centres"], "bounds": {"rbf.centres": [[-0.5, -1.2, -1.5], [1.5, 1.5, 1.2]]}}
    rp = tconfig.build_reparam(tconfig.from_dict(_data(tune=inside)))
    c = np.asarray(rp.to_params({"rbf.centres": jnp.full((27, 3), 40.0)}).rbf.centres)
    np.testing.assert_allclose(c, np.broadcast_to([1.5, 1.5, 1.2], c.shape))


# -- 6: tune_batched checks its config; estimate refuses an unknown name -------------------------------------
def test_tune_batched_checks_a_replaced_config_before_compiling():
    from tuning.batched import tune_batched

    cfg = tconfig.from_dict(_data())
    bad = dataclasses.replace(cfg, optimizer=dataclasses.replace(cfg.optimizer, estimator="adjoint"))
    with pytest.raises(ParameterError, match=r"optimizer.estimator = 'adjoint'.*allowed: \['auto', 'pathwise'"):
        tune_batched(bad, [(2e4, 6e5, 1.5)])
    bad = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, freqs="1.0"))
    with pytest.raises(ParameterError, match=r"train.freqs = '1.0' must be a list"):
        tune_batched(bad, [(2e4, 6e5, 1.5)])


def test_estimate_refuses_an_unknown_estimator():
    from tuning import estimators
    from tuning.config import OptimizerConfig

    from .fakes import Fake, scenarios

    cfg = OptimizerConfig(estimator="adjoint")  # not checked: what a dataclasses.replace gives
    z = {"a": jnp.asarray(0.2)}
    sc = scenarios(3, 1)
    dz = {"a": jnp.zeros((3, 2))}
    for call in (lambda: estimators.estimate(cfg, Fake(), z, sc, 0.0, dz, jnp.asarray(0.1), False),
                 lambda: estimators.candidate_loss(cfg, Fake(), z, sc, 0.0, dz)):
        with pytest.raises(ParameterError, match=r"optimizer.estimator = 'adjoint' is not a known"):
            call()


# -- 7 and 8: what each verdict checked ----------------------------------------------------------------------
def _record(loss, r_train, r_heldout, radius_max=1.0):
    """A certification record of :func:`tuning.certify.certify` with these worst radii (nominal report ok)."""
    from tuning import pipeline

    sp = {k: {"mean": 1e-3, "std": 0.0} for k in ("rmse", "maxae", "maxae_worst")}
    sp.update(diverged=0, n_scenarios=2, not_ok=0)
    verdicts = {"property1": True, "lyapunov": True, "euler": True, "sampled_loop": True, "theorem1": None}
    rec = {"stability": {"verdicts": verdicts, "loop_radius": {"0.1": 0.9}, "ok": True},
           "sets": {name: {"loss": loss + i, "spread": sp, "by_frequency": {}, "radius": {"max": r}}
                    for i, (name, r) in enumerate((("train", r_train), ("heldout", r_heldout)))}}
    rec["passes"] = pipeline.set_verdicts(rec, radius_max)
    return rec


def _report(dtype, picked, cands, records):
    from tuning import pipeline

    rep = json.loads(open("tuning/results/robust_membranes/report.json").read())
    rep = copy.deepcopy(rep)
    x64 = dtype == "float64"
    for c in records.values():
        c["certified"] = c["passes"]["both"] if x64 else None
    rec, usable = pipeline.recommend(records)
    rep.update(dtype=dtype, picked=picked, candidates_pass=cands, certification=records, recommended=rec,
               radius_max=1.0, candidates_certified={k: (v if x64 else None) for k, v in cands.items()},
               certification_note=pipeline.certification_note(x64, bool(usable), 1.0))
    return rep


def test_verdicts_per_set_and_the_recommendation_rule():
    from tuning import pipeline

    # tiny, float64: the tuned point passes on training (0.9999) and fails on held-out (1.018)
    recs = {"start": _record(6.4, 0.936, 0.933), "tuned": _record(5.4, 0.9999, 1.018),
            "baseline": _record(5.9, 0.978, 0.995)}
    assert recs["tuned"]["passes"] == {"train": True, "heldout": False, "both": False}
    assert pipeline.recommend(recs) == ("baseline", ["start", "baseline"])
    # tiny, float32: the tuned point's float32 radii (1.02 / 1.04) fail: the same rule picks the baseline
    recs32 = {"start": _record(6.5, 0.936, 0.933), "tuned": _record(5.4, 1.02, 1.04),
              "baseline": _record(6.0, 0.978, 0.995)}
    assert pipeline.recommend(recs32)[0] == "baseline"
    none = {"start": _record(6.5, 1.2, 1.1), "tuned": _record(5.4, 1.02, 1.04)}
    assert pipeline.recommend(none) == ("start", [])


def test_console_and_report_say_what_each_verdict_checked():
    from tuning.report import console_lines, markdown

    recs = {"start": _record(6.4, 0.936, 0.933), "tuned": _record(5.4, 0.9999, 1.018),
            "baseline": _record(5.9, 0.978, 0.995)}
    rep = _report("float64", "best_batch", {"final": False, "best_batch": True}, recs)
    lines = console_lines(rep)
    tuned = [l for l in lines if l.lstrip().startswith("tuned")]
    assert tuned[0].endswith("passes the certificate on train worlds: True"), tuned
    assert tuned[1].endswith("passes the certificate on heldout worlds: False"), tuned
    assert tuned[2].endswith("certified (nominal report, every train and heldout world): False"), tuned
    md = markdown(rep)
    assert "the `best_batch` iterate, the lower training objective of the iterates that pass the certificate on " \
           "the training worlds (final: False, best_batch: True)" in md
    assert "| train | tuned |" in md and md.split("| train | tuned |")[1].split("\n")[0].endswith("| True |")
    assert md.split("| heldout | tuned |")[1].split("\n")[0].endswith("| False |")
    assert "Certified (nominal report and every training and held-out world, sampled-loop radii <= 1): " \
           "start True, tuned False, baseline True." in md
    assert "**baseline**" in md and "the certified point with the lowest" not in md
    # no iterate passes: the start point, said as such
    rep = _report("float64", "start (no certified candidate)", {"final": False, "best_batch": False}, recs)
    md = markdown(rep)
    assert "Gradient tuner's point: the START point: no iterate passes the certificate on the training worlds " \
           "(final: False, best_batch: False)." in md
    assert "`start (no certified candidate)` iterate" not in md
    assert console_lines(rep)[-1].startswith("gradient tuner: no iterate passed the certificate on the training")


def test_float32_report_certifies_nothing_and_recommends_by_the_float32_check():
    from tuning.report import console_lines, markdown

    recs = {"start": _record(6.5, 0.936, 0.933), "tuned": _record(5.4, 1.02, 1.04),
            "baseline": _record(6.0, 0.978, 0.995)}
    rep = _report("float32", "final", {"final": True, "best_batch": True}, recs)
    assert rep["recommended"] == "baseline"
    md = markdown(rep)
    assert "NOTHING IS CERTIFIED" in md and "Re-check in float64" in md
    assert "the certified point" not in md and "training objective alone" not in md
    assert "pass the float32 check on both the training and the held-out worlds" in md
    assert "Certified: nothing (float32 run). The float32 check on every training and held-out world, " \
           "sampled-loop radii <= 1: start True, tuned False, baseline True." in md
    tuned = [l for l in console_lines(rep) if l.lstrip().startswith("tuned")]
    assert tuned[0].endswith("passes the float32 check on train worlds: False")
    assert "certified: no (float32 run, re-check in float64)" in tuned[2]


# Every field is checked for its type before any range check compares it (these used to raise TypeError
# or ValueError deep in the run: a list as the controller, a string as cvar_alpha or membrane_seed, a
# number as start_params, a list as output.dir), and values the simulator cannot run are refused here.
@pytest.mark.parametrize("override, words", [
    ({"controller": []}, "config.controller = []; allowed: a string"),
    ({"objective": {"cvar_alpha": "s"}}, "objective.cvar_alpha = 's'; allowed: a finite number"),
    ({"objective": {"cvar_alpha": True}}, "objective.cvar_alpha = True; allowed: a finite number"),
    ({"start_params": 3}, "config.start_params = 3; allowed: a string"),
    ({"output": {"dir": []}}, "output.dir = []; allowed: a string"),
    ({"train": {"membrane_seed": "s"}}, "train.membrane_seed = 's'; allowed: an integer"),
    ({"train": {"membrane_seed": -1}}, "train.membrane_seed = -1; allowed: an integer >= 0"),
    ({"optimizer": {"guard": "s"}}, "optimizer.guard = 's'; allowed: true or false"),
    ({"optimizer": {"trim_factor": float("inf")}}, "optimizer.trim_factor = inf; allowed: a finite number"),
    ({"optimizer": {"smoothing_start": "x"}}, "optimizer.smoothing_start = 'x'; allowed: a finite number or unset"),
    ({"optimizer": {"lr": 1e300}}, "optimizer.lr = 1e+300; allowed: (0, 10]"),
    ({"train": {"freqs": [1e300]}}, "train.freqs: 1e+300 Hz; allowed: a frequency in (0, 1000] Hz"),
    ({"heldout": {"duration": 1e300}}, "heldout.duration = 1e+300 s; allowed: (0, 100000] s"),
    ({"train": {"b_scale": [1e300]}}, "train.b_scale/m_scale: 1e+300; allowed: a factor in (0, 100]"),
    ({"train": {"seeds": ["a"]}}, "train.seeds: 'a'; allowed: each element an integer"),
    ({"baseline": {"sigma0": "x"}}, "baseline.sigma0 = 'x'; allowed: a finite number"),
])
def test_every_field_has_its_type_and_range_checked(override, words):
    with pytest.raises(ParameterError) as exc:
        tconfig.load("tuning/configs/tiny.toml", override)
    assert words in str(exc.value), str(exc.value)


def test_every_shipped_config_passes_the_type_checks():
    import glob

    files = sorted(glob.glob("tuning/configs/**/*.toml", recursive=True))
    assert len(files) >= 10
    for f in files:
        tconfig.load(f)
