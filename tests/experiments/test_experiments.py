"""The experiment runner: every table, figure and claim line on a shortened horizon; errors; resuming."""

import argparse
import json
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

import jaxforce as jf
import jaxforce.io
from experiments import cli, figures, paper, report, runner, stats

SHORT = dict(seeds=2, duration_scale=0.05)  # 0.5 s at 0.2 Hz, 0.25 s at 0.5 and 1 Hz


class _Interrupt(BaseException):
    """Stands for Ctrl-C or a kill in the middle of a run."""


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp")
    cfg = runner.Config(out=out, formats=("png", "svg"), **SHORT)

    def interrupted(sims):
        raise _Interrupt

    # a run of everything, interrupted while it computes the second part (table1 is on disk by then) ...
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(runner.PART_FUNCS, "table2", interrupted)
        with pytest.raises(_Interrupt):
            runner.run(cfg, "all", progress=False)
    first = sorted(p.name for p in out.iterdir())
    # ... and run again: it resumes
    second = runner.run(cfg, "all", progress=False)
    return out, first, second


def test_resumes_interrupted_run(short_run):
    out, first, second = short_run
    assert "table1.json" in first and "table2.json" not in first and "REPORT.md" not in first, first
    assert second["parts"]["table1"] == "skipped"
    assert all(second["parts"][p] == "done" for p in runner.PARTS if p != "table1")
    assert second["report"] and (out / "REPORT.md").exists()
    # the manifest keeps, per part, what made its numbers: table1's is the interrupted run's
    man = json.loads((out / "manifest.json").read_text())
    t1, t2 = (json.loads((out / f"{p}.json").read_text()) for p in ("table1", "table2"))
    assert man["parts_made_by"]["table1"] == t1["made_by"] and man["parts_made_by"]["table2"] == t2["made_by"]
    assert set(t1["made_by"]) == set(runner.PROVENANCE) and "jax" in t1["made_by"]["versions"]
    assert t1["made_by"]["created"] <= t2["made_by"]["created"]


def test_provenance_of_parts_written_before_they_carried_it(short_run, tmp_path):
    """A reused part without ``made_by`` (written by an older version) takes the previous manifest's
    record when that run computed it, and nothing when it did not: a rerun never claims its own."""
    src, _, _ = short_run
    out = tmp_path / "o"
    shutil.copytree(src, out)
    for p in ("table1", "table2"):
        d = json.loads((out / f"{p}.json").read_text())
        del d["made_by"]
        (out / f"{p}.json").write_text(json.dumps(d))
    man = json.loads((out / "manifest.json").read_text())
    man.pop("parts_made_by")
    man["git"], man["parts"]["table1"], man["parts"]["table2"] = {"commit": "0" * 40, "dirty": False}, "done", "skipped"
    (out / "manifest.json").write_text(json.dumps(man))
    runner.run(runner.Config(out=out, formats=("png", "svg"), **SHORT), "all", progress=False)
    made = json.loads((out / "manifest.json").read_text())["parts_made_by"]
    assert made["table1"]["git"] == {"commit": "0" * 40, "dirty": False} and made["table2"] is None
    assert made["effort"] == json.loads((out / "effort.json").read_text())["made_by"]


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
            # the peak comes from one place: jaxforce.Metrics' maxae_pct
            s = t1["sim"][n][str(f)]
            np.testing.assert_allclose(s["maxae_pct"]["values"], 100 * np.array(s["maxae"]["values"]) / 0.2)
    rows = (out / "runs.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 3 * 4 * 3 * 2  # conditions x controllers x freqs x seeds
    man = json.loads((out / "manifest.json").read_text())
    assert man["config"]["seeds"] == [0, 1] and "jax" in man["versions"]
    assert man["fingerprints"]["table1"] == t1["fingerprint"]


def test_table_equals_single_runs_over_their_own_duration(short_run):
    """Each frequency's accumulators cover exactly its own duration: a batched entry equals one plain run."""
    out, _, _ = short_run
    t1 = json.loads((out / "table1.json").read_text())
    ctrl = jf.controller("proposed")
    for f, seed in ((0.5, 1), (0.2, 0)):
        dur = paper.DURATIONS[f] * SHORT["duration_scale"]
        res = jf.simulate(ctrl, ctrl.default_params(), jf.world(), jf.sinusoid(f), jax.random.PRNGKey(seed),
                          duration=dur, options=jf.SimOptions(record=False, effort_window=0.25))
        m = jf.metrics(res)
        for k in ("rmse", "mae", "maxae"):
            np.testing.assert_allclose(t1["sim"]["proposed"][str(f)][k]["values"][seed], float(getattr(m, k)),
                                       rtol=1e-9, err_msg=f"{k} {f} Hz")


def test_every_figure_in_every_format(short_run):
    out, _, _ = short_run
    files = json.loads((out / "figures.json").read_text())["files"]
    assert len(files) == 2 * (3 + 3 + 5)
    rep = (out / "REPORT.md").read_text()
    for f in files:
        data = (out / f).read_bytes()
        if f.endswith(".png"):
            assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 400_000, f
            assert f"]({f})" in rep
        else:
            assert f.endswith(".svg") and b"<svg" in data[:2000], f
    assert "tracking_proposed_0.2Hz.png" in " ".join(files)  # the frequency's ".2Hz" is not taken for a suffix


def test_figure_style_and_draw_order():
    keys = [(s["color"], s["linestyle"], s["marker"]) for s in (figures.style(n) for n in paper.CONTROLLERS)]
    for i in range(3):  # colour, line style and marker each distinct per controller
        assert len({k[i] for k in keys}) == len(paper.CONTROLLERS)
    t = np.linspace(0, 1, 50)

    def rs(err):
        return runner.RunSet({}, np.zeros(1), np.full(1, -1), t, np.zeros_like(t), (-err * np.ones((1, 50))).astype(
            np.float32))

    runs = {"pid_dob": rs(0.001), "mfitsmc": rs(0.01), "proposed": rs(0.005)}
    assert figures.draw_order(runs) == ["mfitsmc", "proposed", "pid_dob"]  # the smallest error is drawn last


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
    res = runner.run(runner.Config(out=out, formats=("png", "svg"), **SHORT), "all", progress=False)
    assert set(res["parts"].values()) == {"skipped"}
    assert res["sim_seconds"] == 0.0 and res["report"]


def _other_params():
    p = jf.controller("proposed").default_params()
    return p.replace(gains=p.gains.replace(mu=1.5 * p.gains.mu))


def test_changed_config_recomputes_instead_of_skipping(short_run, tmp_path):
    """Issue 17: a second run with other params must not keep the first run's numbers under its manifest."""
    src, _, _ = short_run
    out = tmp_path / "o"
    shutil.copytree(src, out)
    old = json.loads((out / "table2.json").read_text())
    cfg = runner.Config(out=out, formats=("png", "svg"), params={"proposed": _other_params()}, **SHORT)
    res = runner.run(cfg, "table2", progress=False)
    assert res["parts"] == {"table2": "recomputed"}
    new = json.loads((out / "table2.json").read_text())
    assert new["single_layer"]["0.5"]["rmse"]["values"] != old["single_layer"]["0.5"]["rmse"]["values"]
    man = json.loads((out / "manifest.json").read_text())
    assert man["fingerprints"]["table2"] == new["fingerprint"] != old["fingerprint"]
    # the other parts are another config's: no report mixes them with this one
    assert res["report"] is None and not (out / "REPORT.md").exists() and not (out / "claims.json").exists()
    res = runner.run(cfg, "all", progress=False)
    assert res["parts"]["table2"] == "skipped"
    assert all(res["parts"][p] == "recomputed" for p in runner.PARTS if p != "table2")
    assert res["report"] and "computed again over another config's files" in (out / "REPORT.md").read_text()
    # figure options enter only the figures' fingerprint
    res = runner.run(runner.Config(out=out, formats=("png",), dpi=72, params={"proposed": _other_params()}, **SHORT),
                     "all", progress=False)
    assert res["parts"] == {**{p: "skipped" for p in runner.PARTS}, "figures": "recomputed"}
    files = json.loads((out / "figures.json").read_text())["files"]
    assert all(f.endswith(".png") for f in files) and not list((out / "figures").glob("*.svg"))


def _tuned_dir(tmp_path, controllers=paper.CONTROLLERS, summary=True, name="tissue_box"):
    d = tmp_path / name
    for n in controllers:
        p = _other_params() if n == "proposed" else jf.controller(n).default_params()
        (d / n).mkdir(parents=True)
        jaxforce.io.save_params(d / n / "best_params.json", n, p)
    if summary:
        rates = {n: {"0.5 Hz": 0.25 + 0.1 * i, "1 Hz": 0.125} for i, n in enumerate(controllers)}
        (d / "summary.json").write_text(json.dumps({"pass_rate": rates}))
    return d


def test_tuned_comparison_plumbing(short_run, tmp_path):
    src, _, _ = short_run
    out = tmp_path / "o"
    shutil.copytree(src, out)
    d = _tuned_dir(tmp_path)
    nom = _tuned_dir(tmp_path, summary=False, name="nominal")
    res = runner.run_tuned(runner.Config(out=out, formats=("png", "svg"), **SHORT), [d, nom], "all", progress=False)
    assert set(res["defaults"]["parts"].values()) == {"skipped"}  # the defaults were there already
    tout = out / "tuned-tissue_box"
    assert set(res["tuned"]["tissue_box"]["parts"].values()) == {"done"} and (tout / "REPORT.md").exists()
    assert set(res["tuned"]["nominal"]["parts"].values()) == {"done"} and (out / "tuned-nominal" / "REPORT.md").exists()
    t1 = json.loads((tout / "table1.json").read_text())
    assert t1["config"]["param_files"]["proposed"] == str(d / "proposed" / "best_params.json")
    assert t1["config"]["params"]["proposed"]["gains"]["mu"] == _other_params().gains.mu
    for rep in ((out / "REPORT.md").read_text(), (tout / "REPORT.md").read_text()):
        assert "## Defaults and tuned gain sets (robust over the tissue box)" in rep
        assert "| # | claim | defaults | tuned |" in rep
        assert "| PID+DOB | 25 % | 12 % |" in rep  # pass rates read from summary.json, as percentages
    combined = (out / "REPORT.md").read_text()
    assert "## Defaults and tuned gain sets (on the nominal world)" in combined
    # both folders show tissue_box's summary.json: the defaults' report, which holds both sections, once
    assert combined.count("| PID+DOB | 25 % | 12 % |") == 1 and "The table of the section above" in combined
    assert "| PID+DOB | 25 % | 12 % |" in (out / "tuned-nominal" / "REPORT.md").read_text()
    comp = json.loads((out / "comparison.json").read_text())
    assert set(comp) == {"tissue_box", "nominal"}
    assert set(comp["tissue_box"]["claims"]) == {"defaults", "tuned"}
    assert comp["tissue_box"]["box_pass_rate"]["pass_rate"]["proposed"]
    with pytest.raises(jf.ParameterError, match="distinct names"):
        runner.run_tuned(runner.Config(out=out, **SHORT), [d, d], progress=False)
    (d / "summary.json").unlink()
    from experiments import fair

    md = fair.markdown(out, tout, d, None)
    assert "summary.json` is missing" in md and "jaxforce sweep" in md


def test_tuned_set_missing_names_file_and_command(tmp_path):
    d = _tuned_dir(tmp_path, controllers=("proposed", "wo_smc", "pid_dob"), summary=False)
    with pytest.raises(jf.ParameterError, match=r"mfitsmc/best_params.json' is missing .*jaxforce tune --config "
                                                r"tuning/configs/tissue_box_mfitsmc.toml"):
        runner.run_tuned(runner.Config(out=tmp_path / "o", **SHORT), d, progress=False)
    assert not (tmp_path / "o").exists()  # refused before anything was written
    # a folder of the user's own: no shipped config of its name to advise (td_mfitsmc.toml does not exist)
    td = _tuned_dir(tmp_path, controllers=("proposed", "wo_smc", "pid_dob"), summary=False, name="td")
    with pytest.raises(jf.ParameterError, match=r"jaxforce tune --config YOUR_CONFIG.toml --out .*td/mfitsmc"):
        runner.run_tuned(runner.Config(out=tmp_path / "o", **SHORT), td, progress=False)
    (d / "summary.json").write_text(json.dumps({"pass_rate": {"proposed": {"0.5 Hz": 1.5}}}))
    from experiments import tuned

    with pytest.raises(jf.ParameterError, match=r"pass_rate\['proposed'\]\['0.5 Hz'\] = 1.5 is outside"):
        tuned.load_summary(d)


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


@pytest.mark.parametrize("argv, field", [
    (["--format", "png,gif"], "format = 'png,gif'"),
    (["--dpi", "0"], "dpi = 0 is outside"),
    (["--seeds", "0"], "seeds = 0 is outside"),
    (["--duration-scale", "nan"], "duration_scale = nan is outside"),
    (["--duration-scale", "1e-300"], "duration_scale = 1e-300 is outside the allowed range [0.001, 10]"),  # ran 0 steps
    (["--controllers", ","], "controllers = '' is empty"),
    (["--tuned-dir", "somewhere"], "--tuned-dir = 'somewhere' was given without --tuned"),
    (["--tuned", "--params", "x.json"], "--params = ['x.json'] and --tuned were both given"),
    (["--tuned", "--tuned-dir", "/nonexistent/tb"], "tuned-dir = '/nonexistent/tb' is not a folder"),
    (["--controllers", "proposed,proposed"], "names 'proposed' more than once"),  # ran it twice
    (["--params", "proposed="], "an empty controller name or file"),  # said "'.' is a folder"
])
def test_cli_bad_input_one_line_exit_2(tmp_path, capsys, argv, field):
    from jaxforce.cli import main

    rc = main(["experiment", "all", "--out", str(tmp_path / "o"), "--no-progress", *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and field in err, err
    assert not (tmp_path / "o").exists()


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


def test_claim5_names_each_step_by_its_direction():
    """79 -> 67 -> 61 % printed 'steps: higher, higher' (the earlier share was higher), read as increases."""
    def eff(shares):
        return {"sim": {"single_layer": {fk: {"nn_share_pct": {"mean": v, "std": 0.1, "values": [v]}}
                                         for fk, v in zip(report.FREQ_KEYS, shares)}}}

    down = report.claim5(eff([79.2, 66.5, 61.3]))
    assert down["verdict"] == "does not hold" and "steps: down, down" in down["numbers"]
    up = report.claim5(eff([21.0, 85.0, 95.0]))
    assert up["verdict"] == "holds" and "steps: up, up" in up["numbers"]


def test_an_interrupted_run_of_another_config_leaves_no_old_report(short_run, tmp_path):
    """The report of the old numbers survived a Ctrl-C of a run that had replaced some of them."""
    src, _, _ = short_run
    out = tmp_path / "o"
    shutil.copytree(src, out)
    (out / "comparison.json").write_text("{}")  # as --tuned leaves it
    assert (out / "REPORT.md").exists() and (out / "claims.json").exists()

    def interrupted(sims):
        raise _Interrupt

    cfg = runner.Config(out=out, formats=("png", "svg"), params={"proposed": _other_params()}, **SHORT)
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(runner.PART_FUNCS, "table2", interrupted)
        with pytest.raises(_Interrupt):
            runner.run(cfg, "all", progress=False)
    assert json.loads((out / "table1.json").read_text())["config"]["params"]["proposed"]["gains"]["mu"] == 15.0
    assert not any((out / f).exists() for f in ("REPORT.md", "claims.json", "comparison.json"))


def test_a_one_part_run_keeps_the_manifest_of_the_others(short_run, tmp_path):
    src, _, _ = short_run
    out = tmp_path / "o"
    shutil.copytree(src, out)
    runner.run(runner.Config(out=out, formats=("png", "svg"), **SHORT), "effort", progress=False)
    man = json.loads((out / "manifest.json").read_text())
    assert man["parts"] == {"effort": "skipped"} and set(man["fingerprints"]) == set(runner.PARTS)
    assert set(man["parts_made_by"]) == set(runner.PARTS)


def test_box_rates_for_the_nominal_sets_from_any_folder(tmp_path, monkeypatch):
    """The nominal sets show the tissue_box folder's pass rates; run from another folder they were 'missing'."""
    from experiments import fair

    monkeypatch.chdir(tmp_path)
    s = fair.load_summary_for(Path("tuning/results/nominal"))
    assert s is not None and s["pass_rate"]["proposed"]


def test_cli_refuses_unstable_or_doubled_parameter_files(tmp_path, capsys):
    from jaxforce.cli import main

    p = jf.controller("proposed").default_params()
    jaxforce.io.save_params(tmp_path / "neg.json", "proposed", p.replace(gains=p.gains.replace(mu=-1.0)))
    jaxforce.io.save_params(tmp_path / "ok.json", "proposed", p)
    base = ["experiment", "table1", "--out", str(tmp_path / "o"), "--no-progress"]
    assert main(base + ["--params", str(tmp_path / "neg.json")]) == 2
    err = capsys.readouterr().err.strip()
    # the file named, and no advice of an --allow-unstable flag that experiment does not have
    assert "neg.json" in err and "Hurwitz" in err and "allow" not in err and "\n" not in err, err
    assert main(base + ["--params", str(tmp_path / "ok.json"), "--params", f"proposed={tmp_path / 'neg.json'}"]) == 2
    assert "two parameter files" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
