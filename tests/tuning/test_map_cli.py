"""`jaxforce map` as a command: its output folder (overwrite policy, --force, resume), bad input and --help.

The sweeps and the per-point tuning are replaced by fakes (``jaxforce.run_sweep``, ``oracle.tune_points``):
these tests are about what the command checks, writes and keeps, not about the map's numbers
(tests/tuning/test_tissue_box.py runs the real ones on tiny designs)."""

from __future__ import annotations

import json
import shutil
from types import SimpleNamespace

import numpy as np
import pytest

import jaxforce
from jaxforce.cli.main import main
from tuning.tissue import mapping, oracle

TINY = ["--grid", "1x2", "--budget", "1", "--duration", "0.05", "--controller", "pid_dob", "--controller", "proposed",
        "--quiet"]


class Computed(Exception):
    """Raised by a fake that must not be reached."""


@pytest.fixture
def fakes(monkeypatch):
    """Fake sweeps and per-point tuning; ``calls`` counts them (``tune`` lists the controllers tuned)."""
    calls = {"sweep": 0, "tune": [], "interrupt": None}

    def run_sweep(cfg, out=None, progress=False):
        calls["sweep"] += 1
        n, ctrls = len(jaxforce.plan_sweep(cfg).design.values), list(cfg.controllers)
        return SimpleNamespace(table={"controller": np.repeat(ctrls, n), "maxae": np.full(n * len(ctrls), 0.03),
                                      "status_code": np.zeros(n * len(ctrls), int)})

    def tune_points(controller, membranes, budget, seed, **kw):
        if controller == calls["interrupt"]:
            raise KeyboardInterrupt
        calls["tune"].append(controller)
        n = len(membranes)
        return oracle.PointsResult([None] * n, np.full(n, 0.01), np.full(n, 0.03), np.full(n, 10.0),
                                   np.full(n, 30.0), np.zeros(n, int), (), {"kp": np.arange(n, dtype=float)})

    monkeypatch.setattr(jaxforce, "run_sweep", run_sweep)
    monkeypatch.setattr(oracle, "tune_points", tune_points)
    return calls


def never(monkeypatch):
    """Make any sweep an error: the command must refuse before computing."""

    def run_sweep(*a, **k):
        raise Computed("computed before refusing")

    monkeypatch.setattr(jaxforce, "run_sweep", run_sweep)


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("jaxforce map: error: "), err
    return err


def test_map_refuses_another_studys_folder_unless_forced(fakes, tmp_path, capsys):
    out = str(tmp_path / "map")
    assert main(["map", *TINY, "--out", out]) == 0
    before = (tmp_path / "map" / "map.json").read_text()
    assert main(["map", "--lhs", "2", "--budget", "1", "--duration", "0.05", "--controller", "pid_dob", "--quiet",
                 "--out", out]) == 2
    err = one_line_error(capsys)
    assert "another config" in err and "design.kind" in err and "--force" in err, err
    assert (tmp_path / "map" / "map.json").read_text() == before
    assert main(["map", "--lhs", "2", "--budget", "1", "--duration", "0.05", "--controller", "pid_dob", "--quiet",
                 "--out", out, "--force"]) == 0
    doc = json.loads((tmp_path / "map" / "map.json").read_text())
    assert doc["design"]["kind"] == "lhs" and list(doc["controllers"]) == ["pid_dob"]
    assert not (tmp_path / "map" / "parts" / "controller-proposed.json").exists()  # the old study's parts went


def test_an_interrupted_map_resumes_after_its_last_finished_controller(fakes, tmp_path, capsys):
    out = str(tmp_path / "map")
    fakes["interrupt"] = "proposed"
    assert main(["map", *TINY, "--out", out]) == 130
    assert fakes == {"sweep": 2, "tune": ["pid_dob"], "interrupt": "proposed"}
    fakes.update(sweep=0, tune=[], interrupt=None)
    assert main(["map", *TINY, "--out", out]) == 0
    assert fakes["sweep"] == 0 and fakes["tune"] == ["proposed"]  # the sweeps and pid_dob were kept
    doc = json.loads((tmp_path / "map" / "map.json").read_text())
    assert list(doc["controllers"]) == ["pid_dob", "proposed"]
    assert doc["controllers"]["pid_dob"]["oracle"] == [0.01, 0.01]
    assert "reused sweeps, controller-pid_dob" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["file", "file/sub"])
def test_map_checks_out_before_computing(where, tmp_path, monkeypatch, capsys):
    never(monkeypatch)
    (tmp_path / "file").write_text("not a folder")
    assert main(["map", *TINY, "--out", str(tmp_path / where)]) == 2
    assert "cannot be created" in one_line_error(capsys)
    assert (tmp_path / "file").read_text() == "not a folder"


def test_a_map_json_without_run_json_takes_its_own_study_only(tmp_path, monkeypatch, capsys):
    """A map.json alone, as versions before map folders had a run.json wrote it (here the shipped map's):
    its own command still reruns, another is refused."""
    never(monkeypatch)
    out = tmp_path / "map"
    out.mkdir()
    shutil.copy(oracle.locate(oracle.RESULTS / "map" / "map.json"), out / "map.json")
    before = (out / "map.json").read_text()
    assert main(["map", "--lhs", "4", "--budget", "12", "--out", str(out)]) == 2
    err = one_line_error(capsys)
    assert "another study" in err and "design.n: 1024 -> 4" in err and "--force" in err, err
    assert (out / "map.json").read_text() == before and not (out / "run.json").exists()
    with pytest.raises(Computed):  # the shipped command gets past every check
        main(["map", "--lhs", "1024", "--budget", "12", "--out", str(out)])


@pytest.mark.parametrize("text, words", [
    ("not json", ["is not readable JSON"]),
    ("{}", ["lacks design.kind"]),
    ("[]", ["is a JSON list, not an object"]),
    (None, ["lacks design.columns.membrane.lam"]),
])
def test_replot_of_a_bad_map_json_is_one_line(text, words, fakes, tmp_path, capsys):
    out = tmp_path / "map"
    if text is None:  # a written map without its design's columns
        assert main(["map", *TINY, "--out", str(out)]) == 0
        doc = json.loads((out / "map.json").read_text())
        del doc["design"]["columns"]
        text = json.dumps(doc)
    out.mkdir(exist_ok=True)
    (out / "map.json").write_text(text)
    capsys.readouterr()
    assert main(["map", "--replot", "--out", str(out)]) == 2
    err = one_line_error(capsys)
    assert "map.json" in err and all(w in err for w in words), err


def test_flags_that_would_be_ignored_are_refused(fakes, tmp_path, capsys):
    out = str(tmp_path / "map")
    assert main(["map", *TINY, "--out", out]) == 0
    capsys.readouterr()
    assert main(["map", "--replot", "--lhs", "8", "--controller", "bogus", "--seed", "-5", "--freq", "nan",
                 "--out", out]) == 2
    err = one_line_error(capsys)
    assert "--replot" in err and "--lhs --controller --seed --freq given" in err, err
    fakes["sweep"] = 0
    assert main(["map", "--lhs", "4", "--nu", "1.3", "--controller", "pid_dob", "--out", str(tmp_path / "lhs")]) == 2
    assert "--nu = 1.3 with --lhs" in one_line_error(capsys)
    assert fakes["sweep"] == 0 and not (tmp_path / "lhs").exists()


@pytest.mark.parametrize("limit", ["nan", "0", "-5", "inf"])
def test_memory_limit_must_be_a_positive_number(limit, tmp_path, monkeypatch, capsys):
    never(monkeypatch)
    assert main(["map", *TINY, "--memory-limit", limit, "--out", str(tmp_path / "map")]) == 2
    err = one_line_error(capsys)
    assert f"--memory-limit = {limit}" in err and "allowed range: a finite number of bytes > 0" in err, err
    assert not (tmp_path / "map").exists()


def test_plan_chunks_does_not_suggest_shrink_when_not_one_point_fits():
    with pytest.raises(jaxforce.ParameterError) as exc:
        oracle.plan_chunks(4, 1000, 10.0, "shrink")
    assert "--too-large shrink" not in str(exc.value) and "at least 1000 bytes" in str(exc.value)
    with pytest.raises(jaxforce.ParameterError, match="memory_limit|--memory-limit"):
        oracle.plan_chunks(4, 1000, float("nan"))


def test_help_states_the_default_out_and_the_shipped_command(capsys):
    assert main(["map", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "default tuning/results/tissue_box/map, the shipped 1024-point map" in text
    assert "jaxforce map --lhs 1024 --budget 12 --out tuning/results/tissue_box/map" in text
    assert "--lhs 256" not in text and "until" not in text and "python -m" not in text
    assert "--force" in text


def test_a_controller_given_twice_is_refused(tmp_path, monkeypatch, capsys):
    never(monkeypatch)  # used to be accepted into the study, and mapped twice
    assert main(["map", *TINY, "--controller", "proposed", "--out", str(tmp_path / "map")]) == 2
    assert "names 'proposed' more than once; allowed: each once" in one_line_error(capsys)
    assert not (tmp_path / "map").exists()
