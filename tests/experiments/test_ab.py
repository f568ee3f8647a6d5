"""`python -m experiments.bench.ab`: bad flags named alone, the shipped ab.json not replaced by another
baseline without --force, a manifest in the file it writes. No tree is measured (``_measure`` is faked)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from experiments.bench import ab

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def no_measuring(monkeypatch):
    def fail(*a, **k):
        raise AssertionError("measured before the flags were checked")

    monkeypatch.setattr(ab, "_run_in", fail)
    monkeypatch.chdir(ROOT)


def test_each_bad_flag_is_named_alone(no_measuring, tmp_path, capsys):
    out = str(tmp_path / "ab.json")
    assert ab.main(["--baseline", "HEAD", "--rounds", "0", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--rounds = 0" in err and ">= 1" in err and "--metrics" not in err, err
    assert ab.main(["--baseline", "HEAD", "--metrics", "single_ms,nope", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "nope" in err and "--rounds" not in err, err
    assert ab.main(["--out", out]) == 2
    assert "--baseline REV is required" in capsys.readouterr().err
    assert not Path(out).exists()


def test_help_marks_baseline_required_and_gives_defaults(capsys):
    with pytest.raises(SystemExit):
        ab.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--baseline REV (required)" in text
    assert "(default 3)" in text and "default experiments/bench/results/ab.json" in text


def test_shipped_ab_json_of_another_baseline_is_refused(no_measuring, tmp_path, capsys):
    # a copy of the shipped table (baseline 107462d), so that a regression cannot touch the tracked file
    shipped = tmp_path / "ab.json"
    shipped.write_text((ROOT / ab.DEFAULT_OUT).read_text())
    before = shipped.read_text()
    assert ab.main(["--baseline", "HEAD", "--out", str(shipped)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "another study" in err and "baseline" in err and "--force" in err, err
    assert shipped.read_text() == before


def test_writes_a_manifest_and_reruns_only_the_same_study(monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr(ab, "_measure", lambda rev, wanted, rounds: {
        m: {"before": [1.0] * rounds, "after": [2.0] * rounds} for m in wanted})
    out = str(tmp_path / "ab.json")
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    argv = ["--baseline", "HEAD", "--rounds", "1", "--metrics", "single_ms", "--out", out]
    assert ab.main(argv) == 0
    doc = json.loads(Path(out).read_text())
    assert doc["manifest"]["config"] == {"baseline": head, "rounds": 1, "metrics": ["single_ms"]}
    assert doc["manifest"]["git"] and doc["rows"][0]["ratio"] == 2.0
    assert ab.main(argv) == 0  # the same study: replaced
    assert ab.main(argv[:3] + ["2"] + argv[4:]) == 2
    assert "rounds: 1 -> 2" in capsys.readouterr().err
    assert ab.main(argv[:3] + ["2"] + argv[4:] + ["--force"]) == 0
    assert json.loads(Path(out).read_text())["rounds"] == 2
