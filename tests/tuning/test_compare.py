"""tuning.compare: the cost ratio's timing, and the whole study at a toy scale (slow)."""

import dataclasses
import json
import subprocess
import sys

import pytest

from ..helpers import assert_module_refuses


def test_cost_ratio_is_taken_within_each_round(monkeypatch):
    """fwd and grad alternate; each round's ratio uses that round's two timings, so a load step
    that slows both alike leaves the ratio unchanged, while the ratio of medians would not."""
    import tuning.compare as cmp

    # Round r: fwd takes f_r, grad takes 3 f_r; the machine slows down 10x after round 2.
    durations = [d for r in range(5) for d in ((1.0, 3.0) if r < 2 else (10.0, 30.0))]
    clock = {"t": 0.0, "i": 0, "start": True}

    def perf_counter():
        if clock["start"]:
            clock["start"] = False
            return clock["t"]
        clock["t"] += durations[clock["i"]]
        clock["i"] += 1
        clock["start"] = True
        return clock["t"]

    monkeypatch.setattr(cmp.time, "perf_counter", perf_counter)
    f, g, ratio = cmp._time_pair(lambda: 0.0, lambda: 0.0, (), rounds=5)
    assert ratio["median"] == pytest.approx(3.0) and ratio["q25"] == ratio["q75"] == pytest.approx(3.0)
    assert f["median"] == 10.0 and g["median"] == 30.0
    assert "IQR 3.00-3.00x" in cmp._iqr({"grad_ratio_iqr": [3.0, 3.0], "timing_rounds": 5})
    assert cmp._iqr({}) == ""  # files written before the IQR was recorded


@pytest.mark.slow
def test_compare_smoke_writes_every_file(tmp_path):
    out = tmp_path / "c"
    run = subprocess.run([sys.executable, "-m", "tuning.compare", "--problems", "paper", "--seeds", "2",
                          "--budget", "108", "--methods", "pathwise,cmaes", "--out", str(out), "--quiet"],
                         capture_output=True, text=True, timeout=1200)
    assert run.returncode == 0, run.stderr[-2000:]
    res = json.loads((out / "compare.json").read_text())
    p = res["problems"]["paper"]
    assert set(p["methods"]) == {"pathwise", "cmaes"}
    assert p["cost"]["grad_ratio_iqr"][0] <= p["cost"]["grad_ratio"] <= p["cost"]["grad_ratio_iqr"][1]
    assert (out / "compare.md").exists() and (out / "compare.png").exists()


def test_train_objective_override_replaces_fields_and_names_bad_input():
    from jaxforce import ParameterError
    from tuning.compare import train_objective_override
    from tuning.config import ObjectiveConfig

    base = ObjectiveConfig()
    got = train_objective_override(["maxae=pnorm", "p=16"])(base)
    assert got.maxae == "pnorm" and got.p == 16.0 and got.w_rmse == base.w_rmse
    for bad, word in ((["bogus=1"], "bogus"), (["p"], "'p'"), (["p=abc"], "abc"), (["radius_forces=1"], "radius_forces")):
        with pytest.raises(ParameterError, match=word):
            train_objective_override(bad)


def test_compare_cli_refuses_a_bad_surrogate_before_compiling(tmp_path):
    assert_module_refuses("tuning.compare", ["--train-objective", "maxae=foo", "--out", tmp_path / "never"],
                          ["objective.maxae", "foo"], tmp_path / "never")


@pytest.mark.parametrize("args, words", [
    (["--problems", "paper", "--budget", "5"], ["--budget = 5", "one auto step", "'paper'", ">= 48"]),
    (["--problems", "paper", "--methods", "pathwise", "--budget", "5"], ["one pathwise step", ">= 12"]),
    (["--problems", "paper", "--methods", "cmaes", "--budget", "20"], ["one pycma generation", ">= 54"]),
    (["--problems", "robust", "--methods", "smoothing", "--budget", "60"], ["one smoothing step", ">= 96"]),
])
def test_compare_cli_refuses_a_budget_below_one_step_before_compiling(args, words, tmp_path):
    assert_module_refuses("tuning.compare", [*args, "--out", tmp_path / "never"], words, tmp_path / "never")


@pytest.mark.parametrize("items, words", [
    (["bogus=1"], ["--optimizer", "bogus"]),
    (["estimator=zero_order"], ["estimator is set by --methods"]),
    (["iterations=3"], ["iterations is set by --budget"]),
    (["guard_scale=0.5"], ["optimizer.guard_scale = 0.5", "allowed: a number in [1, 1000]"]),
    (["resample_noise=maybe"], ["--optimizer resample_noise = 'maybe' is not a bool (true or false)"]),
    (["smoothing_start=wide"], ["--optimizer smoothing_start = 'wide' is not a float or none"]),
    (["smoothing_start=-0.1"], ["optimizer.smoothing_start = -0.1"]),
])
def test_compare_cli_refuses_a_bad_optimizer_override_before_compiling(items, words, tmp_path):
    args = [a for it in items for a in ("--optimizer", it)]
    assert_module_refuses("tuning.compare", ["--problems", "robust", *args, "--out", tmp_path / "never"], words,
                          tmp_path / "never")


def test_optimizer_override_replaces_only_the_named_fields():
    from tuning.compare import PROBLEMS, load_problem, optimizer_override

    cfg = load_problem(PROBLEMS["robust"], optimizer_override(["guard_scale=1", "lr=0.2"]))
    base = load_problem(PROBLEMS["robust"])
    assert base.optimizer.guard_scale == 8 and cfg.optimizer.guard_scale == 1.0 and cfg.optimizer.lr == 0.2
    assert dataclasses.replace(cfg.optimizer, guard_scale=8, lr=base.optimizer.lr) == base.optimizer
    # booleans are spelt true / false, in any case
    off = load_problem(PROBLEMS["robust"], optimizer_override(["resample_noise=False"])).optimizer
    assert base.optimizer.resample_noise is True and off.resample_noise is False
    assert dataclasses.replace(off, resample_noise=True) == base.optimizer
    # a field that is unset by default (float | None) can be set, and unset with none
    smooth = load_problem(PROBLEMS["paper"], optimizer_override(["smoothing_start=0.3", "smoothing_end=0"])).optimizer
    assert (smooth.smoothing_start, smooth.smoothing_end) == (0.3, 0.0) and smooth.sigma_start == 0.3
    unset = optimizer_override(["smoothing_start=none"])(smooth)
    assert unset.smoothing_start is None and unset.smoothing_end == 0.0


def test_the_gap_to_pycma_has_a_paired_bootstrap_interval():
    """The interval of the medians' relative difference: exact for a constant ratio, containing the
    point estimate, deterministic, narrower with more seeds, and recorded beside each target."""
    import numpy as np

    from tuning.compare import _targets, relative_median_interval
    from tuning.compare_report import _ci

    rng = np.random.default_rng(3)
    b = 3.9 + 0.08 * rng.standard_normal(40)
    lo, hi = relative_median_interval(1.02 * b[:5], b[:5])
    assert lo == pytest.approx(0.02, abs=1e-12) and hi == pytest.approx(0.02, abs=1e-12)
    a = b + 0.08 * rng.standard_normal(40)
    few, many = relative_median_interval(a[:5], b[:5]), relative_median_interval(a, b)
    assert few == relative_median_interval(a[:5], b[:5])
    for (lo, hi), n in ((few, 5), (many, 40)):
        d = (np.median(a[:n]) - np.median(b[:n])) / np.median(b[:n])
        assert lo <= d <= hi
    assert many[1] - many[0] < few[1] - few[0]
    with pytest.raises(ValueError, match="paired"):
        relative_median_interval(a[:5], b[:4])

    def final(v):
        return {"train": {"median": float(np.median(v)), "per_seed": list(v)},
                "heldout": {"median": float(np.median(v)), "per_seed": list(v)}}

    out = {"budget": 100, "methods": {"cmaes": {"final": final(b[:5])},
                                      "pathwise": {"final": final(1.02 * b[:5]), "sims": [0, 100],
                                                   "train": [list(b[:5]), list(1.02 * b[:5])]}}}
    _targets("paper", out)
    row = out["targets"]["pathwise"]
    assert row["ci_train"] == pytest.approx([0.02, 0.02]) and not row["met"]
    assert _ci(row, "ci_train") == " [+2.0, +2.0]" and _ci({}, "ci_train") == ""  # files without one
