"""pycma baseline (budget), batched per-problem tuning, bad input of issues 15/17 (clear errors before compiling)."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce
from jaxforce import ParameterError
from tuning import config as tconfig
from tuning.baseline import default_popsize, generations, run_baseline

from ..helpers import assert_tree_allclose
from .fakes import Fake, config_data, scenarios

def _data(**over):
    return config_data(optimizer={"iterations": 3, "guard": True, "resample_noise": False,
                                  **over.pop("optimizer", {})}, **over)


# -- pycma ---------------------------------------------------------------------------
@pytest.mark.parametrize("budget", [36, 50, 107, 200])
def test_pycma_never_exceeds_its_budget(budget):
    obj, sc = Fake(), scenarios(4, 3)
    z0 = {"a": jnp.asarray(0.0), "b": jnp.asarray([0.0, 0.0])}
    pop = default_popsize(3)
    assert pop == 7  # pycma's 4 + floor(3 ln 3)
    evals = []
    res = run_baseline(obj, lambda g: sc, z0, method="cmaes", popsize=0, sigma0=0.3, budget=budget, seed=0,
                       eval_fn=lambda z: evals.append(1) or 0.0, progress=False)
    assert res["sims"] <= budget and res["sims"] == (budget // (pop * 4)) * pop * 4
    assert res["popsize"] == pop and res["generations"] == budget // (pop * 4)


def test_pycma_improves_and_handles_bounds_in_z():
    obj, sc = Fake(amp=0.0), scenarios(4, 3, spread=0.0)  # minimum at x = 1
    z0 = {"a": jnp.asarray(0.0), "b": jnp.asarray([0.0, 0.0])}
    res = run_baseline(obj, lambda g: sc, z0, method="cmaes", popsize=0, sigma0=0.5, budget=4 * 7 * 60, seed=1,
                       progress=False)
    x = np.concatenate([np.ravel(res["z"][k]) for k in sorted(res["z"])])
    np.testing.assert_allclose(x, 1.0, atol=1e-3)


def test_budget_below_one_generation_is_an_error(tmp_path, capsys):
    with pytest.raises(ParameterError, match=r"baseline.budget = 10 simulations is smaller than one cmaes generation"):
        generations(10, 9, 6)
    with pytest.raises(ParameterError, match=r"baseline.budget = 20 .*popsize 9 x 3 scenarios = 27.*allowed: >= 27"):
        tconfig.from_dict(_data(train={"freqs": [0.2, 0.5, 1.0]}, baseline={"method": "cmaes", "budget": 20}))
    bad = tmp_path / "bad.toml"
    bad.write_text('[tune]\nparams = ["gains.mu"]\n[train]\nfreqs = [1.0]\nseeds = [0]\n'
                   '[optimizer]\niterations = 1\n[baseline]\nbudget = 3\n')
    from jaxforce.cli.main import main

    assert main(["tune", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "baseline.budget = 3" in err[0] and "allowed: >= " in err[0]


# -- bad input -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "over, match",
    [
        ({"optimizer": {"estimator": "adjoint"}}, r"optimizer.estimator = 'adjoint'.*allowed: \['auto', 'pathwise'"),
        ({"optimizer": {"guard_scale": 0.5}}, r"optimizer.guard_scale = 0.5; allowed: a number in \[1, 1000\]"),
        ({"optimizer": {"guard": False, "guard_scale": 4}}, r"optimizer.guard_scale = 4 needs optimizer.guard = true"),
        ({"tune": {"params": ["rbf.nope"]}}, r"unknown parameter 'rbf.nope'.*allowed"),
        ({"train": {"freqs": []}}, r"train.freqs is empty"),
        ({"heldout": {"membranes": [], "n_sampled": 0}}, r"heldout.membranes is empty and heldout.n_sampled = 0"),
        ({"train": {"seeds": []}}, r"train.seeds is empty"),
        ({"tune": {"params": ["rbf.centres"], "rbf_box": [[0.1, -1.5, -1.5], [1.5, 1.5, 1.5]]}},
         r"rbf.centres\[0\] = \[0.0, -1.0, -1.0\] is outside the RBF input box"),
        ({"tune": {"params": ["rbf.centres"], "rbf_box": [[0, 0], [1, 1]]}}, r"tune.rbf_box"),
    ],
)
def test_bad_input_names_field_value_and_range(over, match):
    with pytest.raises(ParameterError, match=match):
        tconfig.from_dict(_data(**over))


def test_params_file_with_an_array_of_the_wrong_shape(tmp_path):
    ctrl = jaxforce.controller("proposed")
    p = ctrl.default_params()
    good = jaxforce.io.params_to_json("proposed", p)
    path = tmp_path / "p.json"
    for leaf, value in (("scale", [5e-4, 2e-3]), ("centres", np.zeros((27, 2)).tolist())):
        bad = json.loads(json.dumps(good))
        bad["params"]["rbf"][leaf] = value
        path.write_text(json.dumps(bad))
        with pytest.raises(ParameterError, match=rf"{leaf}.*shape"):
            tconfig.from_dict(_data(start_params=str(path)))


def test_highdim_config_tunes_over_100_scalars_in_reverse_mode():
    cfg = tconfig.load("tuning/configs/highdim.toml")
    rp = tconfig.build_reparam(cfg)
    z = rp.init()
    n = tconfig.count_scalars(z)
    assert n >= 100 and n == 6 + 27 * 3 + 27 + 3
    assert not tconfig.uses_forward_mode(cfg.optimizer, n)
    # centres stay inside the box for any z (bounded identity), and z0 maps back to the start
    lo, hi = tconfig.rbf_box(cfg)
    q = rp.to_params({**z, "rbf.centres": jnp.full((27, 3), 40.0)})
    assert np.all(np.asarray(q.rbf.centres) <= hi) and np.all(np.asarray(q.rbf.centres) >= lo)
    assert_tree_allclose(rp.to_params(z).rbf, rp.base.rbf, rtol=1e-9, atol=1e-12)


def test_resume_without_a_checkpoint_is_exit_2(tmp_path, capsys):
    from jaxforce.cli.main import main

    assert main(["tune", "--config", "tuning/configs/tiny.toml", "--out", str(tmp_path / "none"), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "--resume: nothing to resume" in err and "none" in err
    assert not (tmp_path / "none").exists()  # nothing left behind that looks like a result


@pytest.mark.parametrize("value, words", [("0.5", ["optimizer.guard_scale = 0.5", "allowed: a number in [1, 1000]"]),
                                          ("4", ["optimizer.guard_scale = 4", "needs optimizer.guard = true"])])
def test_guard_scale_flag_is_checked_before_compiling(value, words, tmp_path, capsys):
    from jaxforce.cli.main import main

    out = tmp_path / "never"
    assert main(["tune", "--config", "tuning/configs/tiny.toml", "--out", str(out), "--guard-scale", value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in words), err
    assert not out.exists()


def test_cli_help_texts():
    import argparse

    from tuning.cli import add_arguments

    p = argparse.ArgumentParser()
    add_arguments(p)
    helps = {a.dest: a.help for a in p._actions}
    for k in ("seed", "iterations", "lr", "batch_size", "estimator", "per_scenario"):
        assert helps[k], k


# -- batched per-problem tuning ----------------------------------------------------------
def test_batched_tuning_checks_its_problems_before_compiling():
    # (that batched tuning equals tuning each problem alone: the two-device test below)
    from tuning.batched import tune_batched

    cfg = tconfig.from_dict(_data())
    # the sweep's physical limits (one definition): nu in (1, 5], gamma >= 0
    with pytest.raises(ParameterError, match=r"membrane.nu = 0.5 is outside the allowed range \(1, 5\]"):
        tune_batched(cfg, [(2e4, 6e5, 0.5)])
    with pytest.raises(ParameterError, match=r"membrane.gamma = -1 is outside the allowed range \[0, inf\)"):
        tune_batched(cfg, [(2e4, -1.0, 1.5)])
    with pytest.raises(ParameterError, match="list of problems is empty"):
        tune_batched(cfg, [])


_SHARDED = """
import json, sys
from jaxforce._xla.flags import apply
apply(n_devices=2)
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
from tuning import config as tconfig
from tuning.batched import scenarios_for_membrane, tune_batched
from tuning.objective import make_objective
from tuning.optimize import Tuner
cfg = tconfig.from_dict(json.loads(sys.argv[1]))
mems = [(2.0e4, 6.0e5, 1.5), (6.0e4, 3.0e6, 1.7), (3.0e4, 1.0e6, 1.3)]
res = tune_batched(cfg, mems)
ctrl, _ = tconfig.start_params(cfg)
rp = tconfig.build_reparam(cfg)
obj = make_objective(ctrl, rp, cfg.train, cfg.objective)
err, loss_err, same_accepted = 0.0, 0.0, True
tu = Tuner(obj, scenarios_for_membrane(cfg.train, *mems[0]), cfg.optimizer, cfg.seed)
for m, r in zip(mems, res):
    tu.train = scenarios_for_membrane(cfg.train, *m)  # same shapes: one compile serves every problem
    alone = tu.run(tu.init(rp.init()), progress=False)
    for k in alone.z:
        a, b = np.asarray(r["z_final"][k]), np.asarray(alone.z[k])
        err = max(err, float(np.max(np.abs(a - b) / (1e-12 + np.abs(b)))))
    la, lb = (np.asarray([h["loss"] for h in h_], float) for h_ in (r["history"], alone.history))
    loss_err = max(loss_err, float(np.max(np.abs(la - lb) / np.abs(lb))))
    same_accepted &= [h["accepted"] for h in r["history"]] == [h["accepted"] for h in alone.history]
print(json.dumps({"devices": len(jax.devices()), "n": len(res), "rel_err": err, "loss_err": loss_err,
                  "same_accepted": same_accepted, "objectives": [r["objective"] for r in res],
                  "starts": [r["start_objective"] for r in res],
                  "boundaries": [float(r["params"].smc.boundary) for r in res]}))
"""


def test_batched_tuning_split_over_two_devices_equals_each_problem_alone():
    """Batched tuning (three problems on two XLA host devices, so one padded slot) equals tuning each
    problem alone: final point, per-step losses and accepted steps; each ends no worse than its start."""
    import os
    import subprocess
    import sys

    data = _data(optimizer={"iterations": 2})
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", _SHARDED, json.dumps(data)], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["devices"] == 2 and got["n"] == 3
    assert got["rel_err"] < 1e-9 and got["loss_err"] < 1e-9 and got["same_accepted"]
    assert all(o <= s for o, s in zip(got["objectives"], got["starts"])) and got["boundaries"] == [0.0] * 3
    assert len(set(got["objectives"])) == 3  # three different problems


# -- honest headline and history plot (issue 17) -------------------------------------------
def test_headline_when_no_iterate_is_certified():
    from types import SimpleNamespace

    from tuning.pipeline import _compare

    hist = [{"iteration": i, "sims": 10 * (i + 1), "eval_exact": 5.0 - i} for i in range(4)]
    st = SimpleNamespace(history=hist, sims=40)
    b = {"method": "cmaes", "history": [{"sims": 36, "eval_exact": 4.5}], "sims": 36, "wall_s": 0.0, "popsize": 9,
         "generations": 1}
    v = _compare(st, b, 6.0, 0.0, None, picked="start (no certified candidate)", returned_loss=6.0)
    assert "START" in v["verdict"] and "target met" not in v["verdict"] and v["grad_final"] == 6.0
    assert "its last iterate, uncertified, reached 2" in v["verdict"]  # the monitoring curve's last value
    v = _compare(st, b, 6.0, 0.0, None, picked="final", returned_loss=2.0)
    assert v["grad_final"] == 2.0 and "does NOT beat" not in v["verdict"]
    # An uncertified baseline point: the verdict says whether the gradient tuner's point is certified.
    v = _compare(st, b, 6.0, 0.0, None, picked="final", returned_loss=2.0, base_ok=False, grad_ok=True)
    assert "FAILS" in v["verdict"] and "passes it" in v["verdict"]
    v = _compare(st, b, 6.0, 0.0, None, picked="final", returned_loss=2.0, base_ok=False, grad_ok=False)
    assert "FAILS" in v["verdict"] and "so does the gradient tuner's point" in v["verdict"]
    assert "passes it" not in v["verdict"]


def test_history_figure_notes_clipping_and_a_pinned_bound(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tuning.report import history_figure

    h = [{"iteration": i, "loss": 3.0 - 0.1 * i, "skipped": False, "grad_norm": {"gains.mu": 10.0 ** (i * 10)},
          "grad_norm_total": 10.0 ** (i * 10), "clipped": i > 0, "values": {"gains.mu": 10.0 + i},
          **({"eval_exact": 3.0 - 0.2 * i} if i % 2 == 0 else {})} for i in range(5)]
    h[2]["loss"], h[2]["skipped"], h[2]["grad_norm"] = None, True, {"gains.mu": None}
    fig = history_figure(h, 1.0, {"gains.alpha": ["lower", 1e-3]}, plt)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("4 of 5 steps clipped" in t for t in texts)
    assert any("gains.alpha pinned at its lower bound" in t for t in texts)
    labels = [l.get_label() for l in fig.axes[0].lines]
    assert any("best so far" in l for l in labels)
    assert "objective" in fig.axes[0].get_ylabel() and "mN" in fig.axes[0].get_ylabel()
    fig.savefig(tmp_path / "loss.png")
    plt.close(fig)


def test_report_budget_line_says_what_a_simulation_costs():
    from tuning.report import markdown

    rep = json.loads(open("tuning/results/robust_membranes/report.json").read())
    rep["comparison"]["grad_cost_ratio"] = 4.25
    budget = lambda r: next(l for l in markdown(r).splitlines() if l.startswith("Budget:"))
    assert "forward runs, so each simulation costs one forward run" in budget({**rep, "estimator": "zero_order"})
    line = budget({**rep, "estimator": "pathwise"})
    assert "about 4.25x a forward run" in line and "zero_order" not in line


def _history(norms, losses):
    return [{"grad_norm_total": g, "loss": L} for g, L in zip(norms, losses)]


def test_gradient_spikes_suggest_a_sampling_estimator_only_when_steps_spike():
    from tuning.pipeline import SPIKE_RATIO, gradient_spikes

    calm = _history([3.0, 0.5, 80.0, 2.0] * 5, [4.0, 3.9, 3.8, 3.7] * 5)  # at most 21x the median loss
    r = gradient_spikes(calm, "pathwise")
    assert r["spikes"] == 0 and r["hint"] is None and r["steps"] == 20
    # 2 of 20 steps at 1e6 x the loss: a tenth of the run spikes -> the hint, with the counts
    rough = _history([3.0] * 18 + [4e6, 1e26], [4.0] * 20)
    r = gradient_spikes(rough, "pathwise")
    assert r["spikes"] == 2 and r["ratio_max"] == pytest.approx(2.5e25)
    assert "spiked in 2 of 20 steps" in r["hint"] and "--estimator zero_order --guard-scale 8" in r["hint"]
    # one spike in 20 is below the share; the threshold is a strict ratio to the median |loss|
    assert gradient_spikes(_history([3.0] * 19 + [1e9], [4.0] * 20), "windowed")["hint"] is None
    edge = _history([SPIKE_RATIO * 4.0] * 20, [4.0] * 20)
    assert gradient_spikes(edge, "pathwise")["spikes"] == 0
    # skipped (non-finite) steps are left out; zero-order estimates are not pathwise derivatives
    holes = rough + _history([None, float("nan")], [None, 4.0])
    assert gradient_spikes(holes, "smoothing")["steps"] == 20
    assert gradient_spikes(rough, "zero_order") is None and gradient_spikes(rough, "alpha_order") is None
    assert gradient_spikes(_history([None], [None]), "pathwise") is None


def test_report_carries_the_gradient_spike_hint():
    from tuning.report import markdown

    rep = json.loads(open("tuning/results/robust_membranes/report.json").read())
    assert "spiked" not in markdown({**rep, "gradient_spikes": None})
    md = markdown({**rep, "gradient_spikes": {"steps": 20, "spikes": 5, "ratio_max": 1e9, "hint": "The pathwise "
                                              "gradient spiked in 5 of 20 steps"}})
    assert "The pathwise gradient spiked in 5 of 20 steps" in md
