"""The run-folder policy (jaxforce.rundir) and the simulate job's pure parts (jaxforce.runs)."""

import json

import pytest

import jaxforce as jf
from jaxforce import rundir
from jaxforce.runs import SimulateConfig, build, fingerprint_config, format_summary


def test_fresh_resume_refuse_force(tmp_path):
    cfg = {"a": 1, "b": [1.0, 2.0]}
    rd = rundir.prepare(tmp_path / "r", cfg, command="x")
    assert not rd.resumed and json.loads((tmp_path / "r" / "run.json").read_text())["fingerprint"] == rd.fingerprint
    (rd.path / "part.npz").write_text("data")
    rd = rd.mark_part("p1", "fp1", ["part.npz"])
    # same config, resume: the part is reused; another part fingerprint is not
    again = rundir.prepare(tmp_path / "r", {"b": [1.0, 2.0], "a": 1}, command="x", resume=True)
    assert again.resumed and again.part_ok("p1", "fp1") and not again.part_ok("p1", "fp2")
    # same config without resume: a fresh start in place
    assert not rundir.prepare(tmp_path / "r", cfg, command="x").part_ok("p1", "fp1")
    rd = rundir.prepare(tmp_path / "r", cfg, command="x").mark_part("p1", "fp1", ["part.npz"])
    # another config: refused, naming the difference; forced: the old part's files are removed
    with pytest.raises(jf.ParameterError, match=r"a: 1 -> 2.*--force"):
        rundir.prepare(tmp_path / "r", {**cfg, "a": 2}, command="x")
    with pytest.raises(jf.ParameterError, match="`jaxforce x` run"):
        rundir.prepare(tmp_path / "r", cfg, command="y")
    forced = rundir.prepare(tmp_path / "r", {**cfg, "a": 2}, command="x", force=True)
    assert not (tmp_path / "r" / "part.npz").exists() and forced.parts == {}


def test_resume_needs_something_and_flags_must_agree(tmp_path):
    with pytest.raises(jf.ParameterError, match="nothing to resume"):
        rundir.prepare(tmp_path / "empty", {}, command="x", resume=True)
    assert not (tmp_path / "empty").exists()
    assert not rundir.prepare(tmp_path / "auto", {}, command="x", resume="auto").resumed
    assert rundir.prepare(tmp_path / "auto", {}, command="x", resume="auto").resumed
    with pytest.raises(jf.ParameterError, match="contradict"):
        rundir.prepare(tmp_path / "x", {}, command="x", force=True, resume=True)
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "a.csv").write_text("1")
    with pytest.raises(jf.ParameterError, match="no run.json"):
        rundir.prepare(tmp_path / "foreign", {}, command="x")
    assert rundir.prepare(tmp_path / "foreign", {}, command="x", force=True).path.is_dir()
    assert (tmp_path / "foreign" / "a.csv").exists()  # files no run recorded are never deleted


def test_fingerprint_is_order_free_and_value_sensitive():
    assert rundir.fingerprint({"a": 1, "b": 2}) == rundir.fingerprint({"b": 2, "a": 1})
    assert rundir.fingerprint({"a": 1.0}) != rundir.fingerprint({"a": 1.0 + 1e-15})


def test_fingerprint_follows_the_params_file_content(tmp_path):
    p = jf.controller("proposed").default_params()
    jf.save_params(tmp_path / "p.json", "proposed", p)
    cfg = SimulateConfig(params_file=str(tmp_path / "p.json"), duration=0.05)
    a = rundir.fingerprint(fingerprint_config(cfg))
    jf.save_params(tmp_path / "p.json", "proposed", p.replace(gains=p.gains.replace(mu=9.0)))
    assert rundir.fingerprint(fingerprint_config(cfg)) != a


def test_build_checks_before_compiling():
    with pytest.raises(jf.ParameterError, match="stage travel"):
        build(SimulateConfig(x0=-0.05))
    with pytest.raises(jf.ParameterError, match="F_d = 0 N"):
        build(SimulateConfig(freq=0.0))
    build(SimulateConfig(freq=0.0, offset=0.05))  # a constant preload is a reference


def test_diverged_summary_prints_no_metrics():
    doc = {"controller": "proposed", "world": "default", "membrane": "m.json", "reference": "sinusoid 1 Hz",
           "seeds": [3], "status": "diverged", "metrics": None,
           "diverged": [{"seed": 3, "ok": False, "step": 12, "t": 0.012, "reason": "non-finite state"}]}
    text = format_summary(doc)
    assert "DIVERGED: seed 3: non-finite state at step 12 (t = 0.0120 s)" in text and "RMSE" not in text
