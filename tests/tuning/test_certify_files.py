"""`jaxforce tune --certify FILE`: the certificate of given parameter files on a config's worlds."""

from __future__ import annotations

import json

import pytest

import jaxforce
from jaxforce.cli import main
from tuning import certify as cert
from tuning import config as tconfig

TINY = "tuning/configs/tiny.toml"
F0 = (0.02, 0.1, 0.2)


def _one_line(capsys) -> str:
    err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_certify_files_gives_the_tuning_runs_certificate(tmp_path, capsys):
    cfg = tconfig.load(TINY)
    ctrl = jaxforce.controller("proposed")
    p = ctrl.default_params()
    # a set whose sampled loop is unstable on the nominal world (a large proportional gain) next to the defaults
    hot = p.replace(gains=p.gains.replace(mu=p.gains.mu * 400))
    files = []
    for name, q in (("defaults", p), ("hot", hot)):
        f = tmp_path / f"{name}.json"
        jaxforce.io.save_params(f, "proposed", q)
        files.append(str(f))
    out = tmp_path / "cert"
    assert main(["tune", "--config", TINY, "--certify", files[0], "--certify", files[1], "--out", str(out)]) == 0
    doc = json.loads((out / "certify.json").read_text())
    assert set(doc["files"]) == set(files) and doc["manifest"]["seed"] == cfg.seed
    world = jaxforce.world("default", "single_layer")
    for f, q in zip(files, (p, hot)):
        rec = doc["files"][f]
        radius = max(float(jaxforce.loop_radius(ctrl, cert.exact(q), world, F)) for F in F0)
        assert rec["sets"]["train"]["radius"]["max"] == pytest.approx(radius, rel=1e-10)  # the training world
        assert rec["certified"] == (radius <= cfg.optimizer.radius_max and rec["passes"]["heldout"])
    assert doc["files"][files[0]]["certified"] is True and doc["files"][files[1]]["certified"] is False
    text = capsys.readouterr().out
    assert "CERTIFIED" in text and "NOT certified" in text and "| `" in (out / "certify.md").read_text()
    # the files are the study: a changed file into the same folder is refused unless --force
    jaxforce.io.save_params(files[1], "proposed", p.replace(gains=p.gains.replace(mu=p.gains.mu * 2)))
    assert main(["tune", "--config", TINY, "--certify", files[0], "--certify", files[1], "--out", str(out)]) == 2
    assert "another config" in _one_line(capsys)


def test_certify_bad_input_exit_2_before_compiling(tmp_path, capsys):
    pid = "tuning/results/tissue_box/pid_dob/best_params.json"
    mine = "tuning/results/tissue_box/proposed/best_params.json"
    base = ["tune", "--config", TINY, "--out", str(tmp_path / "never")]
    assert main(base + ["--certify", pid]) == 2
    assert "pid_dob" in _one_line(capsys)
    assert main(base + ["--certify", mine, "--certify", mine]) == 2
    assert "given twice" in _one_line(capsys)
    assert main(base + ["--certify", str(tmp_path / "missing.json")]) == 2
    assert "missing.json" in _one_line(capsys)
    assert main(base + ["--certify", mine, "--resume"]) == 2
    assert "--resume" in _one_line(capsys)
    assert main(base + ["--certify", mine, "--check-grad"]) == 2
    assert "--certify" in _one_line(capsys)
    assert not (tmp_path / "never").exists()
