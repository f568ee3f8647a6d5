"""Tests of tuning/tissue: box checks and bad input, the oracle map (tiny designs, short horizons)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import jaxforce
from jaxforce import ParameterError
from tuning.tissue import box, mapping, oracle

from ..helpers import assert_module_refuses

SHORT = 0.2  # s: a few hundred control steps keep each compile and run short


def test_box_is_the_spec_box_with_the_issue_spacing():
    b = box.tissue_box()
    assert b["membrane.lam"] == (5e3, 1e5, True)
    assert b["membrane.a_hc"] == (5.0, 100.0, False)
    assert b["membrane.nu"] == (1.2, 1.9, False)
    s = box.BoxSample()
    assert "--range membrane.a_hc=5:100 " in s.command(["proposed"], {})
    assert "--lhs 2048" in s.command(["proposed"], {})
    assert "--offset" not in s.command(["proposed"], {})  # the paper's reference
    pre = box.BoxSample(offset=0.0025)
    assert " --offset 0.0025 " in pre.command(["proposed"], {})
    assert box.sweep_config(pre, ["proposed"]).offset == 0.0025


@pytest.mark.parametrize("ranges, field", [
    ({"membrane.nu": (1.0, 1.9, False)}, "membrane.nu.lo = 1.0"),
    ({"membrane.a_hc": (-1.0, 50.0, False)}, "membrane.a_hc.lo = -1.0"),
    ({"membrane.lam": (5e4, 1e4, True)}, "membrane.lam = 50000.0:10000.0"),
    ({"plant.m": (0.1, 0.2, False)}, "'plant.m'"),
])
def test_box_ranges_outside_the_spec_are_refused(ranges, field):
    with pytest.raises(ParameterError, match=field.replace(".", r"\.").replace("(", r"\(")):
        box.check_ranges(ranges)


@pytest.mark.parametrize("kw, field", [({"n": 0}, "n = 0"), ({"seed": -1}, "seed = -1"),
                                       ({"freq": 0.0}, "freq = 0.0"), ({"world": "moon"}, "world = 'moon'"),
                                       ({"offset": -0.001}, r"offset = -0.001 N; allowed: a preload in \[0, 0.02\)"),
                                       ({"offset": 0.02}, "offset = 0.02 N")])
def test_box_sample_bad_input(kw, field):
    with pytest.raises(ParameterError, match=field):
        box.BoxSample(**kw).check()


def test_cli_bad_input_exit_2_one_line(tmp_path):
    assert_module_refuses("tuning.tissue.cli", ["--grid", "0x4", "--out", tmp_path / "never"],
                          ["n_lam = 0", "[1, 4096]"], tmp_path / "never")
    assert_module_refuses("tuning.tissue.box_cli", ["--preload", "0.05", "--out", tmp_path / "never"],
                          ["offset = 0.05 N", "[0, 0.02)"], tmp_path / "never")


def test_plan_chunks_shrinks_or_refuses():
    assert oracle.plan_chunks(100, 10, 1e6) == (100, None)
    chunk, note = oracle.plan_chunks(100, 1000, 25_000)
    assert chunk == 25 and "chunks of 25" in note
    with pytest.raises(ParameterError, match="at most 25 points"):
        oracle.plan_chunks(100, 1000, 25_000, "refuse")
    with pytest.raises(ParameterError, match="not even one point fits; allowed: a memory limit of at least 1000000000 bytes"):
        oracle.plan_chunks(1, 10**9, 1e3)


def test_map_design_memory_refused_before_compiling():
    d = mapping.MapDesign(kind="grid", n_lam=2, n_a_hc=2, duration=SHORT)
    with pytest.raises(ParameterError, match="tissue map: 4 points need"):
        mapping.run_map(d, ("pid_dob",), budget=1, memory_limit=1.0, too_large="refuse")


def test_membranes_of_design_sets_gamma():
    m = oracle.membranes_of_design(("membrane.lam", "membrane.a_hc"), np.array([[1e4, 20.0]]), 1.7)
    np.testing.assert_allclose(m, [[1e4, 1.5 * 20.0 * 1e4, 1.7]])


@pytest.fixture(scope="module")
def tiny_map():
    """A 1 x 2 grid, PID+DOB from its defaults, 2 iterations per point, 0.2 s runs."""
    d = mapping.MapDesign(kind="grid", n_lam=1, n_a_hc=2, duration=SHORT, seed=11)
    sweep = jaxforce.run_sweep(d.sweep_config(["pid_dob"], {}), None, progress=False)
    p = jaxforce.plan_sweep(d.sweep_config(["pid_dob"], {}))
    mem = oracle.membranes_of_design(p.design.names, p.design.values, d.nu)
    res = oracle.tune_points("pid_dob", mem, 2, d.seed, duration=SHORT, start="")
    return d, sweep, mem, res


def test_oracle_start_equals_the_sweep_on_the_same_run(tiny_map):
    _, sweep, _, res = tiny_map
    np.testing.assert_allclose(res.start_maxae, mapping._maxae_of(sweep.table, "pid_dob"), rtol=1e-9)


def test_oracle_is_no_worse_than_its_start(tiny_map):
    """Re-simulate the returned gains on each point's training run: never worse than the start there."""
    import jax

    from tuning.batched import scenarios_for_membrane
    from tuning.config import build_reparam, start_params
    from tuning.objective import ObjectiveConfig, make_objective

    d, _, mem, res = tiny_map
    cfg = oracle.map_config("pid_dob", iterations=2, freq=d.freq, duration=SHORT, world=d.world,
                            train_seed=d.seed + 1, start="")
    ctrl, p0 = start_params(cfg)
    obj = make_objective(ctrl, build_reparam(cfg), cfg.train, ObjectiveConfig(**oracle.MAP_OBJECTIVE), checkpoint=False)
    for i, m in enumerate(mem):
        sc = scenarios_for_membrane(cfg.train, *map(float, m))
        tuned = float(jax.jit(obj.loss_params)(res.params[i], sc)[0])
        start = float(jax.jit(obj.loss_params)(p0, sc)[0])
        assert np.isfinite(tuned) and tuned <= start + 1e-9
        np.testing.assert_allclose(min(res.train_tuned[i], res.train_start[i]), tuned, rtol=1e-9)
    assert np.all(np.isfinite(res.maxae)) and res.maxae.shape == (2,)


def test_map_files(tiny_map, tmp_path):
    d, sweep, mem, res = tiny_map
    rob = mapping._maxae_of(sweep.table, "pid_dob")
    fake = {"design": {**dataclasses.asdict(d), "columns": {"membrane.lam": mem[:, 0].tolist(),
                                                             "membrane.a_hc": (mem[:, 1] / 1.5 / mem[:, 0]).tolist()}},
            "budget_iterations": 2, "sweep_s": 0.0, "notes": [], "robust_params": {}, "robust_set": "best", "commands": {"robust": "x", "default": "y"},
            "controllers": {"pid_dob": {"oracle": res.maxae.tolist(), "robust": rob.tolist(), "default": rob.tolist(),
                                        "gains": {k: v.tolist() for k, v in res.gains.items()},
                                        "tune_s": 0.0, "pass_rate": {"oracle": oracle.pass_rate(res.maxae),
                                                                     "robust": oracle.pass_rate(rob),
                                                                     "default": oracle.pass_rate(rob)}}}}
    paths = mapping.write(fake, tmp_path, ["jaxforce", "map"])
    assert all(p.exists() for p in paths)
    back = json.loads((tmp_path / "map.json").read_text())
    assert back["controllers"]["pid_dob"]["oracle"] == res.maxae.tolist()
    md = (tmp_path / "map.md").read_text()
    assert "| pid_dob |" in md
    # the oracle's gains per point: the box config's tuned scalars of each point's own set, one md row each
    assert set(back["controllers"]["pid_dob"]["gains"]) == {"kp", "ki", "kd", "f_q"}
    for path, vals in back["controllers"]["pid_dob"]["gains"].items():
        assert vals == [float(np.asarray(jaxforce.paths.get_path(p, path))) for p in res.params]
        assert f"| pid_dob | `{path}` |" in md
    # the stiffness the table sorts by: dF/dx = nu lam x^(nu-1) at x = (0.1 N / lam)^(1/nu)
    lam, nu = mem[:, 0], mem[:, 2]
    x = (mapping.STIFFNESS_FORCE / lam) ** (1 / nu)
    np.testing.assert_allclose(mapping.contact_stiffness_of(fake), nu * lam * x ** (nu - 1), rtol=1e-12)
    # --replot rewrites map.md (and map.png) from map.json alone, with the run's own command
    (tmp_path / "map.md").unlink()
    assert set(mapping.replot(tmp_path)) == {tmp_path / "map.md", tmp_path / "map.png"}
    assert (tmp_path / "map.md").read_text() == md and "Command: `jaxforce map`" in md


def test_rank_correlation_of_the_gains_table():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    assert mapping._rank_correlation(a, a ** 3) == pytest.approx(1.0)
    assert mapping._rank_correlation(a, -a) == pytest.approx(-1.0)
    assert math.isnan(mapping._rank_correlation(a, np.ones(4)))
    # with ties (points that kept the same gain set), against scipy's
    from scipy.stats import spearmanr

    rng = np.random.default_rng(3)
    k, g = rng.lognormal(size=200), np.round(rng.normal(size=200), 1)
    g[:60] = 0.5
    assert mapping._rank_correlation(g, k) == pytest.approx(spearmanr(g, k).statistic, rel=1e-12)


def test_box_evaluate_counts_every_run_once():
    from jaxforce.simulate import STATUS_NAMES

    s = box.BoxSample(n=2, seed=11, duration=SHORT)
    ev = box.evaluate(s, {}, ["pid_dob"])
    r = ev["controllers"]["pid_dob"]
    assert sum(r["status"].values()) == 2 and set(STATUS_NAMES.values()) <= set(r["status"])
    sm = jaxforce.summarize_sweep(ev["table"], "maxae", box.PASS_THRESHOLD)["pid_dob"]
    assert r["n_pass"] == sm["n_pass"] and r["pass_rate"] == pytest.approx(sm["pass_rate"])
    assert ev["command"].startswith("jaxforce sweep --lhs 2 --range membrane.lam=5000:100000:log")
    assert sum(r["failures_by_phase"].values()) == 2 - r["n_pass"]


def test_failures_by_phase_bins_the_time_of_maxae_by_quarter_period():
    # 0.5 Hz: troughs at t = 0, 2, 4 s, peaks at 1, 3 s; the fourth run passes and is not counted
    t = np.array([0.1, 2.3, 0.9, 2.8, 1.2, 3.9, 1.0])
    table = {"controller": np.array(["pid_dob"] * 7), "maxae": np.array([0.03] * 3 + [0.01] + [0.03] * 3),
             "maxae_t": t, "status": np.array(["ok"] * 7), "hurwitz": np.ones(7)}
    assert box.pass_mask(table, "pid_dob").tolist() == [False] * 3 + [True] + [False] * 3
    assert box.by_phase(table, "pid_dob", 0.5) == {"after a trough": 2, "before a peak": 1, "after a peak": 2,
                                                   "before a trough": 1}
    assert sum(box.by_phase(table, "pid_dob", 1.0).values()) == 6


def test_box_summary_pass_rates_have_the_shape_the_fair_comparison_reads(tmp_path):
    import json

    from experiments import tuned
    from tuning.tissue.summary import pass_rates

    s = {"results": {f"{f}Hz": {name: {"controllers": {c: {"pass_rate": rate} for c in ("proposed", "pid_dob")}}
                                for name, rate in (("default", 0.25), ("robust", 0.75))} for f in ("0.5", "1")}}
    rates = pass_rates(s)
    assert rates["proposed"] == {"default 0.5 Hz": 0.25, "robust 0.5 Hz": 0.75, "default 1 Hz": 0.25, "robust 1 Hz": 0.75}
    (tmp_path / "summary.json").write_text(json.dumps({"pass_rate": rates}))
    assert tuned.load_summary(tmp_path)["pass_rate"] == rates


def test_stable_share_counts_unstable_box_membranes(tmp_path, capsys):
    """The share of box membranes whose linearised loop is unstable: the defaults of the proposed
    controller (unstable on stiff tissue at 0.2 N) on more of them than a stable set; bad input is
    exit 2 before anything compiles."""
    from tuning.tissue import stable_share

    assert stable_share.main(["proposed=nope.json"]) == 2
    assert stable_share.main(["--n", "0", "proposed=default"]) == 2
    assert "outside the allowed range" in capsys.readouterr().err
    r = stable_share.radii_on("proposed", "default", *stable_share.sample_membranes(6, 3))
    assert r.shape == (6,) and np.all(np.isfinite(r)) and np.any(r > 1.0)
    soft = jaxforce.controller("proposed").default_params()
    soft = soft.replace(gains=soft.gains.replace(mu=0.5, beta=100.0))
    path = tmp_path / "soft.json"
    jaxforce.save_params(path, "proposed", soft)
    assert stable_share.main(["--n", "6", "--seed", "3", "--out", str(tmp_path), "proposed=default",
                              f"proposed={path}"]) == 0
    doc = json.loads((tmp_path / "stable_share.json").read_text())
    shares = [row["unstable_share"] for row in doc["rows"]]
    assert shares[0] == pytest.approx(np.mean(r > 1.0)) and shares[1] < shares[0]
    # split by bands of each tissue column: every membrane in one band, the counts weighting the shares
    for row in doc["rows"]:
        for k, bands in row["by_tissue"].items():
            n = np.array([b["n"] for b in bands])
            assert n.sum() == 6, k
            share = np.array([b["unstable_share"] if b["n"] else 0.0 for b in bands])
            assert np.sum(n * share) / 6 == pytest.approx(row["unstable_share"]), k
    assert doc["manifest"]["seed"] == 3


def test_schedule_switch_is_the_best_threshold_on_a_toy_box():
    from tuning.tissue import schedule

    a = np.array([10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
    low = np.array([True, True, True, False, False, False])   # the high-gain set passes light damping
    high = np.array([False, False, True, True, True, False])  # the robust set passes the rest, bar one
    t, rate = schedule.best_switch(a, low, high)
    assert t == 25.0 and rate == pytest.approx(5 / 6)  # ties (25 and 35) keep the lower switch
    np.testing.assert_array_equal(schedule.schedule_mask(a, low, high, t), [True, True, True, True, True, False])
    # the ends: every point on one set
    assert schedule.best_switch(a, np.zeros(6, bool), np.ones(6, bool)) == (9.0, 1.0)
    assert schedule.best_switch(a, np.ones(6, bool), np.zeros(6, bool)) == (61.0, 1.0)


@pytest.mark.parametrize("args, words", [
    (["--controllers", "nope"], ["controller = 'nope'", "allowed: ['proposed'"]),
    (["--low", "proposed=no/such.json"], ["--low proposed=no/such.json: no such file"]),
    (["--high", "pid_dob=defaults", "--controllers", "proposed"], ["'pid_dob' is not among the controllers"]),
    (["--low", "proposed"], ["--low 'proposed'", "CONTROLLER=FILE"]),
    (["--lhs", "0"], ["n = 0", "allowed: an integer in [1, 10000000]"]),
    (["--choose-lhs", "2048", "--choose-seed", "2026"], ["is the measured sample itself"]),
])
def test_schedule_cli_bad_input_exit_2_one_line(args, words, tmp_path):
    assert_module_refuses("tuning.tissue.schedule", [*args, "--out", tmp_path / "never"], words, tmp_path / "never")


def test_a_preloaded_box_sample_runs_the_offset_and_is_not_judged_against_the_target():
    s0 = box.BoxSample(n=2, seed=11, duration=SHORT)
    pre = box.BoxSample(n=2, seed=11, duration=SHORT, offset=0.0025)
    q = lambda s: box.evaluate(s, {}, ["pid_dob"])["table"]["rmse"]
    assert not np.allclose(q(pre), q(s0))  # the sweep ran the preloaded reference
    from tuning.tissue.summary import to_markdown

    r = {"controllers": {"pid_dob": {"pass_rate": 1.0, "maxae_mN_quantiles_of_ok": {"p50": 1.0, "p90": 2.0},
                                     "status": {}, "n_points": 2, "n_pass": 2,
                                     "failures_by_phase": dict.fromkeys(box.PHASES, 0)}},
         "command": pre.command(["pid_dob"], {})}
    s = {"criterion": "c", "sample": dataclasses.asdict(pre), "results": {"0.5Hz": {"robust": r, "cmaes": r}}}
    md = to_markdown(s)
    assert "preload 2.5 mN" in md and "--offset 0.0025" in md
    assert "target 90 %: not judged" in md and "met" not in md.split("## Targets")[1].replace("not judged", "")
    s["sample"] = dataclasses.asdict(s0)
    assert "target 90 %: met" in to_markdown(s)


def test_box_cli_with_a_preload_leaves_the_headline_summary_alone(tmp_path):
    # Without --out a preloaded run writes runs/box-preload (relative to the working directory), never the
    # headline folder tuning/results/tissue_box that the README and the fair comparison read.
    import os
    import subprocess
    import sys
    from pathlib import Path

    # this checkout's packages, whichever checkout (if any) the environment has installed
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
    run = subprocess.run([sys.executable, "-m", "tuning.tissue.box_cli", "--n", "2", "--duration", "0.05", "--freq",
                          "0.5", "--controller", "pid_dob", "--preload", "0.0025", "--quiet"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert "preload 2.5 mN" in (tmp_path / "runs" / "box-preload" / "summary.md").read_text()
    assert not (tmp_path / "tuning").exists()


def test_box_cli_refuses_another_studys_summary_before_simulating(tmp_path, monkeypatch, capsys):
    """`jaxforce box` with a small sample used to replace the shipped 2048-point headline in place."""
    import shutil

    from jaxforce.cli import main
    from tuning.tissue import summary

    out = tmp_path / "box"
    out.mkdir()
    shutil.copy(summary.locate(Path(summary.RESULTS) / "summary.json"), out / "summary.json")
    before = (out / "summary.json").read_text()

    def never(*a, **k):
        raise AssertionError("simulated before checking --out")

    monkeypatch.setattr(summary, "box_summary", never)
    assert main(["box", "--n", "2", "--duration", "0.05", "--controller", "proposed", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "another study" in err and "sample.n: 2048 -> 2" in err and "--force" in err, err
    assert (out / "summary.json").read_text() == before
    # the headline's own study (the shipped summary's sample, frequencies and controllers) may replace it
    headline = box.BoxSample(n=2048, seed=2026, duration=5.0, world="default")
    assert summary.check_out(out, summary.identity(headline, (0.5, 1.0), summary.CONTROLLERS)) == out
    (out / "summary.json").write_text("{}")
    assert main(["box", "--n", "2", "--out", str(out)]) == 2 and "not a box summary" in capsys.readouterr().err
    with pytest.raises(AssertionError, match="simulated before"):  # --force goes on to simulate
        main(["box", "--n", "2", "--out", str(out), "--force"])


def test_box_params_set_is_evaluated_alike_and_is_part_of_the_study(tmp_path, capsys):
    """`jaxforce box --params FILE`: a user's set beside the shipped ones, the same sweep; the file is part
    of the study (another file into the same --out is refused), and a file of a controller not evaluated
    or two files of one controller are refused before anything is simulated."""
    from jaxforce.cli import main
    from tuning.tissue import summary

    mine = "tuning/results/tissue_box/proposed/baseline_params.json"  # pycma's set: equal to `cmaes`
    out = tmp_path / "box"
    base = ["box", "--n", "3", "--duration", "0.05", "--freq", "0.5", "--controller", "proposed", "--quiet"]
    assert main(base + ["--params", mine, "--out", str(out)]) == 0
    doc = json.loads((out / "summary.json").read_text())
    sets = doc["results"]["0.5Hz"]
    assert sets["params"]["controllers"]["proposed"]["params"] == mine
    same = ("pass_rate", "n_pass", "status", "maxae_mN_quantiles_of_ok")
    assert {k: sets["params"]["controllers"]["proposed"][k] for k in same} == \
        {k: sets["cmaes"]["controllers"]["proposed"][k] for k in same}
    assert "| proposed | params |" in (out / "summary.md").read_text()
    other = "tuning/results/tissue_box/proposed/best_params.json"
    assert main(base + ["--params", other, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "another study" in err and "params.proposed" in err and "best_params" in err, err
    assert main(base + ["--params", "tuning/results/tissue_box/pid_dob/best_params.json",
                        "--out", str(tmp_path / "b")]) == 2
    assert "controller 'pid_dob' is not evaluated" in capsys.readouterr().err
    assert main(base + ["--params", mine, "--params", other, "--out", str(tmp_path / "c")]) == 2
    assert "two files of one controller" in capsys.readouterr().err
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()
    assert summary.identity(box.BoxSample(n=3), (0.5,), ("proposed",))["params"] == {}


def test_stable_share_checks_every_set_before_computing_any(tmp_path, capsys, monkeypatch):
    """A set whose file is of another controller is refused (exit 2, one line) before the sets before it
    are computed."""
    from tuning.tissue import stable_share

    mine = tmp_path / "proposed.json"
    jaxforce.save_params(mine, "proposed", jaxforce.controller("proposed").default_params())

    def fail(*a, **k):
        raise AssertionError("a set was computed before every set was checked")

    monkeypatch.setattr(stable_share, "radii_on", fail)
    assert stable_share.main(["--n", "2", f"proposed={mine}", f"pid_dob={mine}"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "proposed.json" in err and "'pid_dob'" in err, err


def test_stable_share_help_gives_the_defaults(capsys):
    from tuning.tissue import stable_share

    with pytest.raises(SystemExit):
        stable_share.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default 1024)" in text and "(default 77)" in text


@pytest.mark.parametrize("args, words", [
    (["--freq", "0.5", "--freq", "0.5"], "--freq = [0.5, 0.5] names 0.5 more than once"),
    (["--controller", "proposed", "--controller", "proposed"], "names 'proposed' more than once"),
])
def test_box_cli_refuses_a_repeated_frequency_or_controller(args, words, tmp_path, monkeypatch, capsys):
    from jaxforce.cli import main
    from tuning.tissue import summary

    def never(*a, **k):
        raise AssertionError("simulated before checking the flags")

    monkeypatch.setattr(summary, "box_summary", never)
    assert main(["box", "--n", "2", *args, "--out", str(tmp_path / "box")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "box").exists()


def test_band_rates_put_each_value_in_one_band_the_last_one_closed(monkeypatch):
    x = np.array([5.0, 19.9, 20.0, 60.0, 100.0])
    flags = np.array([True, False, True, True, False])
    rows = box.band_rates(x, flags, (5, 20, 40, 60, 100), "a_hc", "pass_rate")
    assert [r["a_hc"] for r in rows] == [[5, 20], [20, 40], [40, 60], [60, 100]]
    assert [r["n"] for r in rows] == [2, 1, 0, 2]
    assert rows[0]["pass_rate"] == 0.5 and rows[1]["pass_rate"] == 1.0 and math.isnan(rows[2]["pass_rate"])
    assert rows[3]["pass_rate"] == 0.5  # 100 is in the last band
    # by_band is band_rates of one controller's rows and its pass mask
    table = {"controller": np.array(["proposed"] * 5 + ["pid_dob"]), "membrane.a_hc": np.append(x, 50.0)}
    monkeypatch.setattr(box, "pass_mask", lambda t, c: flags)
    assert box.by_band(table, "proposed", (5, 20, 40, 60, 100)) == rows


def test_summary_markdown_shows_each_sets_pass_rate_per_damping_band():
    from tuning.tissue.summary import to_markdown

    bands = box.band_rates(np.array([10.0, 30.0, 35.0]), np.array([True, False, True]), (5, 20, 40, 60),
                           "a_hc", "pass_rate")
    r = {"controllers": {"pid_dob": {"pass_rate": 2 / 3, "maxae_mN_quantiles_of_ok": {"p50": 1.0, "p90": 2.0},
                                     "status": {}, "n_points": 3, "n_pass": 2, "by_a_hc": bands,
                                     "failures_by_phase": dict.fromkeys(box.PHASES, 0)}},
         "command": "jaxforce sweep ..."}
    s = {"criterion": "c", "sample": dataclasses.asdict(box.BoxSample(n=3)), "results": {"0.5Hz": {"robust": r, "cmaes": r}}}
    md = to_markdown(s)
    assert "| controller | set | 5-20 | 20-40 | 40-60 |" in md
    assert "| pid_dob | robust | 100 % | 50 % | - |" in md  # an empty band is a dash, not NaN
    assert "- pid_dob: box pass rate of the robust set 66.7 % [20.8, 93.9] (target 90 %: NOT met)" in md


def test_the_target_line_gives_the_pass_rates_wilson_interval():
    from tuning.tissue.summary import _interval, wilson_interval

    lo, hi = wilson_interval(1784, 2048)  # 87.1 %: a 90 % box pass rate lies outside
    assert lo < 1784 / 2048 < hi < 0.90 and hi - lo == pytest.approx(0.029, abs=0.002)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0  # inside [0, 1] at the ends
    a, b = wilson_interval(20, 100), wilson_interval(200, 1000)
    assert b[1] - b[0] < a[1] - a[0]
    with pytest.raises(ValueError, match="0 <= k <= n"):
        wilson_interval(3, 2)
    assert _interval({"n_pass": 2, "n_points": 3}).startswith(" [") and _interval({"pass_rate": 0.5}) == ""
