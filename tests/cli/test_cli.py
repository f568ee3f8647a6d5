import json

import numpy as np
import pytest

import jaxforce as jf
from jaxforce.cli import main
from jaxforce.io import load_params, save_params


def test_simulate_writes_results(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "--duration", "0.5", "--seeds", "2", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "RMSE" in text and "MaxAE" in text and "Hurwitz" in text
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["seed"] == 0 and doc["seeds"] == [0, 1]
    assert doc["config"]["simulate"]["controller"] == "proposed"
    assert doc["config"]["params"]["gains"]["mu"] == 10.0
    assert doc["config"]["world"]["membrane"]["lam"] == 2e4
    assert "jax" in doc["versions"] and doc["stability"]["ok"] is True
    assert doc["status"]["ok"] is True
    tr = np.load(out / "trajectory.npz")
    assert tr["F"].shape == (500,)
    assert np.isclose(doc["metrics"]["rmse"], np.sqrt(np.mean((tr["F_d"] - tr["F"]) ** 2)))
    assert (out / "tracking.png").stat().st_size > 10_000


def test_simulate_with_params_file_and_membrane_file(tmp_path, capsys):
    p = jf.controller("proposed").default_params()
    p = p.replace(gains=p.gains.replace(mu=8.0))
    save_params(tmp_path / "p.json", "proposed", p)
    name, loaded = load_params(tmp_path / "p.json")
    assert name == "proposed" and float(loaded.gains.mu) == 8.0
    np.testing.assert_array_equal(np.asarray(loaded.rbf.centres), np.asarray(p.rbf.centres))
    (tmp_path / "m.json").write_text(json.dumps({"lam": 3e4, "gamma": 9e5, "nu": 1.4}))
    rc = main(["simulate", "--duration", "0.3", "--params", str(tmp_path / "p.json"), "--membrane",
               str(tmp_path / "m.json"), "--no-plot", "--out", str(tmp_path / "o")])
    assert rc == 0
    doc = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert doc["config"]["params"]["gains"]["mu"] == 8.0 and doc["config"]["world"]["membrane"]["nu"] == 1.4


@pytest.mark.parametrize(
    "args,msg",
    [
        (["--controller", "lqr"], "controller 'lqr' is unknown"),
        (["--membrane", "three_layer"], "membrane preset"),
        (["--world", "gentle"], "world preset"),
        (["--params", "/nonexistent/p.json"], "cannot be read"),
        (["--freq", "-1"], "Reference.freq"),
        (["--substeps", "0"], "World.substeps"),
        (["--duration", "0"], "duration"),
    ],
)
def test_bad_input_clear_error(tmp_path, capsys, args, msg):
    rc = main(["simulate", "--out", str(tmp_path), "--no-plot"] + args)
    assert rc == 2
    assert msg in capsys.readouterr().err


def test_params_file_for_wrong_controller(tmp_path, capsys):
    (tmp_path / "p.json").write_text(json.dumps({"controller": "proposed", "params": {"gains": {"mu": 3.0, "zeta": 1}}}))
    rc = main(["simulate", "--params", str(tmp_path / "p.json"), "--out", str(tmp_path), "--no-plot"])
    assert rc == 2 and "zeta" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{not json")
    rc = main(["simulate", "--params", str(tmp_path / "bad.json"), "--out", str(tmp_path), "--no-plot"])
    assert rc == 2 and "not valid" in capsys.readouterr().err


def test_unstable_gains_refused_then_allowed(tmp_path, capsys):
    p = jf.controller("proposed").default_params()
    save_params(tmp_path / "p.json", "proposed", p.replace(gains=p.gains.replace(mu=-2.0)))
    args = ["simulate", "--duration", "0.2", "--params", str(tmp_path / "p.json"), "--out", str(tmp_path), "--no-plot"]
    assert main(args) == 2 and "Hurwitz" in capsys.readouterr().err
    rc = main(args + ["--allow-unstable"])
    assert rc in (0, 1)
    assert "NOT OK" in capsys.readouterr().out


def test_unusable_output_folder(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    assert main(["simulate", "--out", str(f / "sub"), "--duration", "0.1"]) == 2
    assert "cannot be created" in capsys.readouterr().err
