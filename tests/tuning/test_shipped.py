"""Shipped tuning files are found from any working directory (tuning/shipped.py), and a user's own file of
the same relative name wins."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments import tuned
from tuning import shipped
from tuning.config import load, start_params
from tuning.tissue import oracle, summary


@pytest.fixture
def elsewhere(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_shipped_inputs_load_from_another_folder(elsewhere):
    assert not Path("tuning").exists()
    cfg = load("tuning/configs/tissue_box_proposed.toml")  # its start_params is a shipped path too
    ctrl, params = start_params(cfg)
    assert ctrl.name == "proposed" and params.gains.mu != ctrl.default_params().gains.mu
    f = oracle.robust_params_file("pid_dob")
    assert f.is_absolute() and f.exists() and f == shipped.REPO / "tuning/results/tissue_box/pid_dob/best_params.json"
    m = oracle.map_config("wo_smc", iterations=2, freq=0.5, duration=1.0, world="default", train_seed=1)
    assert m.start_params == str(oracle.robust_params_file("wo_smc"))
    assert all(Path(f).exists() for f in summary.start_files(["proposed", "pid_dob"]).values())  # jaxforce box
    assert tuned.load_summary(oracle.RESULTS)  # the box pass rates of the tuned report
    params_by, files = tuned.load_sets(oracle.RESULTS, ("proposed", "mfitsmc"))
    assert set(params_by) == {"proposed", "mfitsmc"} and all(Path(v).is_absolute() for v in files.values())


def test_a_file_of_the_working_directory_wins(elsewhere):
    mine = elsewhere / "tuning/results/tissue_box/pid_dob/best_params.json"
    mine.parent.mkdir(parents=True)
    mine.write_text(json.dumps({"controller": "pid_dob", "params": {}}))
    assert shipped.locate("tuning/results/tissue_box/pid_dob/best_params.json") == Path(
        "tuning/results/tissue_box/pid_dob/best_params.json")
    assert shipped.locate("no/such/file.toml") == Path("no/such/file.toml")  # the caller's error names it as given
    assert shipped.locate(elsewhere / "x.json") == elsewhere / "x.json"
