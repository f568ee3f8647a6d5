"""The experiment runner: every table, figure and claim line on a shortened horizon; errors; resuming."""

import argparse
import json

import pytest

import jaxforce as jf
import jaxforce.io
from experiments import cli, paper, report, runner, stats

SHORT = dict(seeds=2, duration_scale=0.05)  # 0.5 s at 0.2 Hz, 0.25 s at 0.5 and 1 Hz


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp")
    cfg = runner.Config(out=out, **SHORT)
    first = runner.run(cfg, "table1", progress=False)  # an "interrupted" run that only finished table1
    second = runner.run(cfg, "all", progress=False)
    return out, first, second


def test_resumes_interrupted_run(short_run):
    out, first, second = short_run
    assert first["parts"] == {"table1": "done"} and first["report"] is None
    assert second["parts"]["table1"] == "skipped"
    assert all(second["parts"][p] == "done" for p in runner.PARTS if p != "table1")
    assert second["report"] and (out / "REPORT.md").exists()


def test_every_table_file(short_run):
    out, _, _ = short_run
    for part in ("table1", "table2", "effort", "robustness"):
        for ext in ("json", "csv", "md"):
            assert (out / f"{part}.{ext}").stat().st_size > 0, f"{part}.{ext}"
    for name in ("runs.csv", "claims.json", "manifest.json", "figures.json"):
        assert (out / name).exists()
    t1 = json.loads((out / "table1.json").read_text())
    assert set(t1["sim"]) == set(paper.CONTROLLERS)
    for n in paper.CONTROLLERS:
        for f in paper.FREQS:
            for m in paper.METRICS:
                s = t1["sim"][n][str(f)][m]
                assert len(s["values"]) == 2 and 0.0 < s["mean"] < 0.05
                assert t1["paper"][n][str(f)][m] == paper.TABLE1[n][f][m]
    rows = (out / "runs.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 3 * 4 * 3 * 2  # conditions x controllers x freqs x seeds
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["seeds"] == [0, 1] and "jax" in man["versions"]


def test_every_figure(short_run):
    out, _, _ = short_run
    files = json.loads((out / "figures.json").read_text())["files"]
    assert len(files) == 3 + 3 + 5
    rep = (out / "REPORT.md").read_text()
    for f in files:
        data = (out / f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 400_000, f
        assert f"]({f})" in rep


def test_report_has_every_claim_and_paper_number(short_run):
    out, _, _ = short_run
    rep = (out / "REPORT.md").read_text()
    cl = json.loads((out / "claims.json").read_text())
    assert sorted(cl) == ["1", "2", "3", "4", "5"]
    for k, v in cl.items():
        assert v["verdict"] in ("holds", "does not hold")
        assert f"| {k} | {paper.CLAIMS[int(k)]} | **{v['verdict']}** |" in rep
        if v["verdict"] == "does not hold":
            assert v["likely_reason"]
    for number in ("0.0061", "0.0874", "0.0261", "21.35", "67.63", "14.47"):
        assert number in rep
    assert "Run time:" in rep and "harsh" in rep


def test_rerun_skips_everything(short_run):
    out, _, _ = short_run
    res = runner.run(runner.Config(out=out, **SHORT), "all", progress=False)
    assert set(res["parts"].values()) == {"skipped"}
    assert res["sim_seconds"] == 0.0 and res["report"]


def test_unknown_names_raise(tmp_path):
    with pytest.raises(jf.ParameterError, match="experiment 'table3' is unknown"):
        runner.run(runner.Config(out=tmp_path), "table3")
    with pytest.raises(jf.ParameterError, match="controller 'lqr' is unknown"):
        runner.Config(out=tmp_path, controllers=("proposed", "lqr"))
    with pytest.raises(jf.ParameterError, match="world preset"):
        runner.Config(out=tmp_path, world="moon")


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(jf.ParameterError, match="output folder"):
        runner.run(runner.Config(out=blocker / "sub", **SHORT), "table1", progress=False)


def _args(*argv):
    p = argparse.ArgumentParser()
    cli.add_arguments(p)
    return p.parse_args(list(argv))


def test_parameter_file_for_wrong_controller(tmp_path):
    f = tmp_path / "mf.json"
    jaxforce.io.save_params(f, "mfitsmc", jf.MFITSMCParams())
    with pytest.raises(jf.ParameterError, match="is for controller 'mfitsmc', not 'proposed'"):
        cli.run(_args("table1", "--out", str(tmp_path / "o"), "--params", f"proposed={f}"))
    with pytest.raises(jf.ParameterError, match="this run's controllers"):
        cli.run(_args("table1", "--out", str(tmp_path / "o"), "--params", str(f), "--controllers", "proposed"))


def test_cli_reports_errors_cleanly(tmp_path, capsys):
    from jaxforce.cli import main

    rc = main(["experiment", "table9", "--out", str(tmp_path)])
    assert rc == 2
    assert "experiment 'table9' is unknown" in capsys.readouterr().err


def test_ties_are_not_wins():
    a = {"mean": 1.0, "std": 0.1}
    b = {"mean": 1.1, "std": 0.1}
    c = {"mean": 2.0, "std": 0.1}
    assert stats.compare(a, b) == "tie" and stats.compare(a, c) == "lower" and stats.compare(c, a) == "higher"
    assert stats.ranking({"a": a, "b": b, "c": c}) == [["a", "b"], ["c"]]
    assert stats.reversals({"a": a, "c": c}, {"a": c, "c": a}) == [("a", "c")]


def test_claim1_needs_strict_wins():
    def table(p_mean):
        sim = {n: {str(f): {m: {"mean": 0.01, "std": 0.001} for m in paper.METRICS} for f in paper.FREQS}
               for n in paper.CONTROLLERS}
        for f in paper.FREQS:
            for m in paper.METRICS:
                sim["proposed"][str(f)][m] = {"mean": p_mean, "std": 0.001}
        return {"controllers": list(paper.CONTROLLERS), "sim": sim}

    assert report.claim1(table(0.005))["verdict"] == "holds"
    assert report.claim1(table(0.0095))["verdict"] == "does not hold"  # within the spread: a tie
    assert report.claim1(table(0.02))["verdict"] == "does not hold"


@pytest.mark.slow
def test_full_run(tmp_path):
    """The committed command: 4 controllers x 3 frequencies x 8 seeds x 2 membranes, plus harsh."""
    res = runner.run(runner.Config(out=tmp_path), "all", progress=False)
    assert res["report"]
    cl = json.loads((tmp_path / "claims.json").read_text())
    assert all(v["verdict"] in ("holds", "does not hold") for v in cl.values())
    t1 = json.loads((tmp_path / "table1.json").read_text())
    for n in paper.CONTROLLERS:
        for f in paper.FREQS:
            assert t1["sim"][n][str(f)]["n_diverged"] == 0
            assert t1["sim"][n][str(f)]["rmse"]["mean"] < 0.01
