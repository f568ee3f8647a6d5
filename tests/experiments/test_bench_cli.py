"""`jaxforce bench` flags and output folder: bad input is exit 2 before anything runs, --quick writes a
scratch folder, and a result file of another configuration is not replaced without --force."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.bench import cli as bench_cli
from experiments.bench import report

ROOT = Path(__file__).resolve().parents[2]


def _args(argv):
    import argparse

    p = argparse.ArgumentParser()
    bench_cli.add_arguments(p)
    return p.parse_args(argv)


@pytest.fixture
def calls(monkeypatch):
    """The ``(cfg, out, name)`` of every benchmark the command would run (none is run)."""
    seen = []

    def fake(cfg, out, name="bench"):
        seen.append((cfg, str(out), name))
        return 0

    monkeypatch.setattr(report, "run_benchmark", fake)
    monkeypatch.setattr(bench_cli, "run_benchmark", fake, raising=False)
    return seen


@pytest.mark.parametrize("flags, named", [
    (["--duration", "-1"], "--duration = -1"),
    (["--duration", "0"], "--duration = 0"),
    (["--duration", "nan"], "--duration = nan"),
    (["--duration", "1e300"], "--duration = 1e+300"),  # crashed in the worker, and its traceback was stored
    (["--batch-duration", "0"], "--batch-duration = 0"),
    (["--repeats", "0"], "--repeats = 0"),
    (["--sizes", "4", "0"], "--sizes = 0"),
    (["--devices", "0"], "--devices = 0"),
    (["--chunk", "-3"], "--chunk = -3"),
])
def test_bad_numeric_flag_is_one_line_and_exit_2(tmp_path, capsys, calls, flags, named):
    from jaxforce.cli import main

    out = tmp_path / "bench"
    assert main(["bench", "--quick", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and named in err and "allowed range" in err, err
    assert calls == [] and not out.exists()


def test_quick_writes_a_scratch_folder_and_explicit_flags_are_kept(calls, tmp_path, monkeypatch):
    from jaxforce.cli import main

    monkeypatch.chdir(tmp_path)  # relative default folders land here
    assert main(["bench", "--quick"]) == 0
    assert calls[-1][1] == bench_cli.QUICK_OUT == "runs/bench-quick"
    assert main(["bench", "--quick", "--duration", "0.3", "--repeats", "1"]) == 0
    assert calls[-1][0]["duration"] == 0.3 and calls[-1][0]["repeats"] == 1
    assert main(["bench"]) == 0
    assert calls[-1][1] == bench_cli.SHIPPED_OUT and calls[-1][0]["duration"] == 5.0


def test_result_of_another_configuration_is_not_replaced_without_force(calls, tmp_path, capsys):
    from jaxforce.cli import main

    shipped = tmp_path / "shipped"  # a copy of the shipped full run, so that a regression cannot touch it
    shipped.mkdir()
    (shipped / "bench.json").write_text((ROOT / "experiments" / "bench" / "results" / "bench.json").read_text())
    before = (shipped / "bench.json").read_text()
    assert main(["bench", "--quick", "--out", str(shipped)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "another study" in err and "duration: 5.0 -> 0.05" in err and "--force" in err, err
    assert calls == [] and (shipped / "bench.json").read_text() == before
    # a folder of a quick run: the same configuration is rerun, another one needs --force
    (tmp_path / "bench.json").write_text(json.dumps({"config": bench_cli.config(_args(["--quick"]))}))
    assert main(["bench", "--quick", "--out", str(tmp_path)]) == 0
    assert main(["bench", "--quick", "--sizes", "2", "--out", str(tmp_path)]) == 2
    assert "sizes" in capsys.readouterr().err
    assert main(["bench", "--quick", "--sizes", "2", "--out", str(tmp_path), "--force"]) == 0
    assert len(calls) == 2


def test_help_names_defaults_and_says_what_the_command_does(capsys):
    from jaxforce.cli import main

    assert main(["bench", "--help"]) == 0
    text = "".join(capsys.readouterr().out.split())  # without the line breaks (argparse breaks at '-' too)
    assert "defaultexperiments/bench/results,with--quickruns/bench-quick" in text
    assert "0.05ssingleruns,0.02sbatchedruns,agreementcheckover0.2s" in text
    assert "CLIparses" not in text and ".measure" not in text
