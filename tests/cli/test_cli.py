import json
import math
import os
import stat

import numpy as np
import pytest

import jaxforce as jf
from jaxforce.cli import main
from jaxforce.io import load_params, save_params

DUR = ["--duration", "0.05"]  # one compiled loop shape for the whole module


def test_simulate_writes_results_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    old = os.umask(0o022)
    try:
        rc = main(["simulate", *DUR, "--seeds", "2", "--out", str(out), "--format", "png,svg", "--dpi", "60"])
    finally:
        os.umask(old)
    assert rc == 0
    text = capsys.readouterr().out
    assert "RMSE" in text and "MaxAE" in text and "Hurwitz" in text and "DIVERGED" not in text
    assert "sinusoid 0.5 Hz, 0.2 N peak" in text
    assert "sum|u_NN| (first 0.05 s)" in text and "Theorem 1: rho_hat" in text  # the effort window is the run
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["seed"] == 0 and doc["seeds"] == [0, 1]
    assert doc["config"]["simulate"]["controller"] == "proposed"
    assert doc["config"]["params"]["gains"]["mu"] == 10.0
    assert doc["config"]["world"]["membrane"]["lam"] == 2e4
    assert doc["config"]["world"]["plant"]["travel"] == [-0.01, 0.01]
    assert "jax" in doc["versions"] and "ok" in doc["stability"]
    assert doc["argv"][:2] == ["jaxforce", "simulate"] and "xla_flags" in doc and "git" in doc
    assert doc["status"]["ok"] is True
    tr = np.load(out / "trajectory.npz")
    assert tr["F"].shape == (50,)
    assert np.isclose(doc["metrics"]["rmse"], np.sqrt(np.mean((tr["F_d"] - tr["F"]) ** 2)))
    for name in ("tracking.png", "tracking.svg", "control.png", "control.svg", "metrics.json", "trajectory.npz",
                 "run.json"):
        assert stat.S_IMODE((out / name).stat().st_mode) == 0o644, name  # the umask, not mkstemp's 0600
    assert (out / "tracking.png").stat().st_size > 5_000
    # the same config again: resumed, nothing recomputed, same numbers in --json
    mtime = (out / "trajectory.npz").stat().st_mtime_ns
    rc = main(["simulate", *DUR, "--seeds", "2", "--out", str(out), "--format", "png,svg", "--dpi", "60",
               "--resume", "--json"])
    cap = capsys.readouterr()
    assert rc == 0 and "nothing recomputed" in cap.err
    js = json.loads(cap.out)
    assert js["resumed"] is True and js["status"] == "ok" and js["metrics"]["rmse"]["unit"] == "N"
    assert js["metrics"]["rmse"]["mean"] == pytest.approx(np.mean([m["rmse"] for m in doc["seed_metrics"]]))
    assert (out / "trajectory.npz").stat().st_mtime_ns == mtime
    # another config into the same folder: refused, then forced
    assert main(["simulate", *DUR, "--seeds", "2", "--freq", "1", "--out", str(out), "--no-plot"]) == 2
    assert "simulate.freq: 0.5 -> 1.0" in capsys.readouterr().err
    assert main(["simulate", *DUR, "--freq", "1", "--out", str(out), "--no-plot", "--force", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["reference"] == "sinusoid 1 Hz, 0.2 N peak" and js["resumed"] is False
    assert not (out / "tracking.png").exists()  # the old run's figures do not survive under the new run.json


def test_simulate_with_params_file_and_membrane_file(tmp_path, capsys):
    p = jf.controller("proposed").default_params()
    p = p.replace(gains=p.gains.replace(mu=8.0))
    save_params(tmp_path / "p.json", "proposed", p)
    name, loaded = load_params(tmp_path / "p.json")
    assert name == "proposed" and float(loaded.gains.mu) == 8.0
    np.testing.assert_array_equal(np.asarray(loaded.rbf.centres), np.asarray(p.rbf.centres))
    (tmp_path / "m.json").write_text(json.dumps({"lam": 3e4, "gamma": 9e5, "nu": 1.4}))
    rc = main(["simulate", *DUR, "--params", str(tmp_path / "p.json"), "--membrane",
               str(tmp_path / "m.json"), "--no-plot", "--out", str(tmp_path / "o"), "--reference", "step"])
    assert rc in (0, 1)  # it ran (1: the step's overshoot may be diagnosed); what is tested is the two files
    text = capsys.readouterr().out
    assert "step 0.2 N at 0 s" in text and "Hz" not in text.splitlines()[0]
    doc = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert doc["config"]["params"]["gains"]["mu"] == 8.0 and doc["config"]["world"]["membrane"]["nu"] == 1.4


def test_unstable_gains_refused_then_allowed(tmp_path, capsys):
    p = jf.controller("proposed").default_params()
    save_params(tmp_path / "p.json", "proposed", p.replace(gains=p.gains.replace(mu=-2.0)))
    args = ["simulate", *DUR, "--params", str(tmp_path / "p.json"), "--out", str(tmp_path / "o"), "--no-plot"]
    assert main(args) == 2 and "Hurwitz" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert main(args + ["--allow-unstable"]) in (0, 1)
    assert "NOT OK" in capsys.readouterr().out


def test_diverged_run_reports_no_metrics(tmp_path, capsys):
    # a very stiff membrane pressed 10 mm deep, one RK4 step per sample: the explicit integrator blows up
    (tmp_path / "m.json").write_text(json.dumps({"lam": 1e8, "gamma": 0.0, "nu": 1.5}))
    args = ["simulate", *DUR, "--membrane", str(tmp_path / "m.json"), "--x0", "0.01", "--substeps", "1",
            "--out", str(tmp_path / "o"),
            "--format", "png", "--dpi", "60", "--json"]
    rc = main(args)
    cap = capsys.readouterr()
    js = json.loads(cap.out)
    assert rc == 1 and js["status"] == "diverged" and js["metrics"] is None
    d = js["diverged"][0]
    assert d["step"] >= 0 and d["t"] == pytest.approx(d["step"] * 1e-3)
    assert "DIVERGED" in cap.err and "RMSE" not in cap.err
    # a diverged run fails Theorem 1, whatever share of its few steps met the condition
    assert "[FAIL] Theorem 1 along the run: the run diverged at step" in cap.err and js["stability_ok"] is False
    doc = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert doc["metrics"] is None and doc["status"]["ok"] is False
    assert (tmp_path / "o" / "tracking.png").exists()


def test_diagnosed_run_is_not_reported_ok(tmp_path, capsys):
    """Soft tissue (lam 5e3, nu 1.2) with the default gains limit-cycles: metrics, but status and exit code
    say it is not a force-control result (it used to print status ok and a note)."""
    (tmp_path / "soft.json").write_text(json.dumps({"lam": 5e3, "gamma": 6e5, "nu": 1.2}))
    args = ["simulate", "--duration", "2", "--membrane", str(tmp_path / "soft.json"), "--no-plot"]
    rc = main(args + ["--out", str(tmp_path / "o"), "--json"])
    js = json.loads(capsys.readouterr().out)
    assert rc == 1 and js["status"] == "diagnosed" and js["metrics"]["maxae"]["mean"] > 0.2
    assert js["diagnosis"][0]["name"] == "limit_cycle" and js["diagnosis"][0]["step"] > 0
    doc = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert doc["status"]["ok"] is False and doc["status"]["diagnosis"] == js["diagnosis"]
    assert main(args + ["--out", str(tmp_path / "o"), "--resume"]) == 1
    assert "NOT OK: seed 0: limit_cycle from step" in capsys.readouterr().out


def test_no_theorem1_row_without_the_smc(tmp_path, capsys):
    assert main(["simulate", *DUR, "--controller", "pid_dob", "--no-plot", "--out", str(tmp_path / "o")]) == 0
    text = capsys.readouterr().out
    assert "RMSE" in text and "Theorem 1: rho_hat" not in text and "not applicable (no adaptive SMC)" in text


def test_unusable_output_folder(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    assert main(["simulate", "--out", str(f / "sub"), *DUR]) == 2
    assert "cannot be created" in capsys.readouterr().err
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    assert main(["simulate", "--out", str(tmp_path / "foreign"), *DUR, "--no-plot"]) == 2
    assert "no run.json" in capsys.readouterr().err


def test_version_and_help(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"jaxforce {jf.__version__}"
    for cmd in ("simulate", "export", "sweep"):
        assert main([cmd, "--help"]) == 0
        text = capsys.readouterr().out
        assert "``" not in text and ":func:" not in text and "`" not in text, cmd
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "export" in text and "``" not in text


@pytest.mark.parametrize("cmd", ["simulate", "export", "sweep", "tune",
                                 "experiment"])
def test_every_option_has_help(cmd):
    from jaxforce.cli.main import _parser

    parser, _ = _parser(cmd)
    sub = parser._subparsers._group_actions[0].choices[cmd]
    missing = [a.option_strings or a.dest for a in sub._actions if not a.help]
    assert not missing


def test_tune_json_summary_on_stdout(tmp_path, capsys):
    out = tmp_path / "t"
    argv = ["tune", "--config", "tuning/configs/tiny.toml", "--quiet", "--no-baseline", "--no-grad-check",
            "--iterations", "2", "--out", str(out), "--json", "--grad-cost-ratio", "4", "--estimator", "auto"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    # "auto" resolved from the start's sensitivities (tuning/auto.py), and the report says so
    rep = json.loads((out / "report.json").read_text())
    assert rep["estimator"] == "pathwise" and rep["estimator_choice"]["estimator"] == "pathwise"
    assert rep["optimizer"]["iterations"] == 2 and rep["estimator_choice"]["sensitivity_max"] < 100
    assert "Gradient estimator: `pathwise`, chosen by `auto`" in (out / "report.md").read_text()
    assert doc["out"] == str(out) and doc["recommended"] in ("start", "tuned")
    for w in ("start", "tuned"):
        for s in ("train", "heldout"):
            v = doc["points"][w]["sets"][s]
            assert math.isfinite(v["loss"]) and 0 < v["worst_radius"] < 1.0
    assert (out / "best_params.json").is_file()
