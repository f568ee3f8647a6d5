"""One test per class of bad input, through ``jaxforce.cli.main`` in-process.

Every case must give exit code 2, no traceback, and one line on stderr that
names the field. None of them may compile a closed loop or write a result.
"""

import json

import pytest

import jaxforce as jf
from jaxforce.cli import main
from jaxforce.io import save_params

def clear_error(capsys, argv, field):
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.strip() and not l.startswith(("note:", "WARNING: All log"))]
    assert rc == 2, f"exit {rc}; stderr: {err}"
    assert "Traceback" not in err
    assert len(lines) == 1, lines
    assert field in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def files(tmp_path):
    """A valid params file, and a writer for bad JSON files."""
    good = tmp_path / "good.json"
    save_params(good, "proposed", jf.controller("proposed").default_params())

    def write(name, obj, raw=False):
        p = tmp_path / name
        p.write_text(obj if raw else json.dumps(obj))
        return str(p)

    return good, write


def sim(tmp_path, *args):
    return ["simulate", "--duration", "0.05", "--no-plot", "--out", str(tmp_path / "out"), *args]


def test_string_for_number(tmp_path, capsys, files):
    _, write = files
    p = write("p.json", {"controller": "proposed", "params": {"gains": {"mu": "ten"}}})
    m = write("m.json", {"lam": "stiff", "gamma": 6e5, "nu": 1.5})
    assert "'ten'" in clear_error(capsys, sim(tmp_path, "--params", p), "gains.mu")
    assert "'stiff'" in clear_error(capsys, sim(tmp_path, "--membrane", m), "lam")
    clear_error(capsys, sim(tmp_path, "--freq", "fast"), "--freq")
    clear_error(capsys, ["export", "--params", p], "gains.mu")
    clear_error(capsys, ["sweep", "--duration", "0.05", "--params", p, "--grid", "membrane.nu=1.4,1.5",
                         "--out", str(tmp_path / "s")], "gains.mu")
    clear_error(capsys, ["tune", "--config", "x.toml", "--iterations", "many"], "--iterations")
    clear_error(capsys, ["experiment", "table1", "--seeds", "eight"], "--seeds")


def test_string_in_sweep_grid(tmp_path, capsys):
    clear_error(capsys, ["sweep", "--duration", "0.05", "--grid", "membrane.nu=a:b:3", "--out",
                         str(tmp_path / "s")], "membrane.nu")


def test_missing_field(tmp_path, capsys, files):
    _, write = files
    m = write("m.json", {"lam": 2e4, "nu": 1.5})
    assert "gamma" in clear_error(capsys, sim(tmp_path, "--membrane", m), "missing")
    p = write("p.json", {"params": {}})
    clear_error(capsys, sim(tmp_path, "--params", p), "'controller'")
    clear_error(capsys, ["export", "--params", p], "'controller'")
    clear_error(capsys, ["export", "--format", "yaml"], "--params")


def test_out_of_range(tmp_path, capsys, files):
    _, write = files
    assert "-1" in clear_error(capsys, sim(tmp_path, "--seed", "-1"), "seed")
    clear_error(capsys, sim(tmp_path, "--seeds", "0"), "seeds")
    clear_error(capsys, sim(tmp_path, "--dpi", "0"), "dpi")
    clear_error(capsys, sim(tmp_path, "--peak", "-0.2"), "Reference.peak")
    p = write("p.json", {"controller": "proposed", "params": {"gains": {"alpha": -1}}})
    clear_error(capsys, ["export", "--params", p, "--format", "c-header"], "FeedbackGains.alpha")
    clear_error(capsys, ["export", "--params", p, "--format", "pdf"], "--format")
    shape = write("s.json", {"controller": "proposed", "params": {"rbf": {"scale": [1.0, 2.0]}}})
    clear_error(capsys, sim(tmp_path, "--params", shape), "rbf.scale")
    clear_error(capsys, ["export", "--params", shape], "rbf.scale")


def test_out_of_range_sweep(tmp_path, capsys):
    clear_error(capsys, ["sweep", "--duration", "0.05", "--threshold", "-1", "--grid", "membrane.nu=1.4,1.5",
                         "--out", str(tmp_path / "s")], "threshold")


def test_nan_or_inf(tmp_path, capsys, files):
    _, write = files
    # the line names the allowed range itself, not just "finite" (it said "(-inf, inf)" before)
    assert "allowed range [0, 1000]" in clear_error(capsys, sim(tmp_path, "--freq", "nan"), "freq")
    assert "allowed range [0, 10]" in clear_error(capsys, sim(tmp_path, "--peak", "inf"), "peak")
    clear_error(capsys, sim(tmp_path, "--x0", "inf"), "x0")
    clear_error(capsys, sim(tmp_path, "--duration", "inf"), "duration")
    p = write("p.json", '{"controller": "proposed", "params": {"smc": {"rho": NaN}}}', raw=True)
    clear_error(capsys, sim(tmp_path, "--params", p), "smc.rho")
    clear_error(capsys, ["export", "--params", p], "smc.rho")
    m = write("m.json", '{"lam": Infinity, "gamma": 6e5, "nu": 1.5}', raw=True)
    clear_error(capsys, sim(tmp_path, "--membrane", m), "lam")


def test_empty_list(tmp_path, capsys, files):
    _, write = files
    clear_error(capsys, sim(tmp_path, "--format", ","), "--format")
    p = write("p.json", {"controller": "proposed", "params": {"rbf": {"centres": [], "widths": []}}})
    clear_error(capsys, sim(tmp_path, "--params", p), "rbf.centres")


def test_empty_list_sweep(tmp_path, capsys):
    clear_error(capsys, ["sweep", "--duration", "0.05", "--grid", "membrane.nu=", "--out", str(tmp_path / "s")],
                "membrane.nu")


def test_inconsistent_flags(tmp_path, capsys):
    clear_error(capsys, sim(tmp_path, "--force", "--resume"), "--resume")
    clear_error(capsys, ["sweep", "--random", "3", "--lhs", "3"], "--lhs")


def test_degenerate_physical_input(tmp_path, capsys):
    line = clear_error(capsys, sim(tmp_path, "--x0", "5"), "x0")
    assert "travel" in line and "[-0.01, 0.01] m" in line
    line = clear_error(capsys, sim(tmp_path, "--freq", "0"), "freq")
    assert "0 N" in line
    clear_error(capsys, sim(tmp_path, "--peak", "0"), "peak")
    clear_error(capsys, sim(tmp_path, "--reference", "step", "--peak", "0"), "peak")
    assert not (tmp_path / "out").exists()  # nothing written that looks like a result


def test_resume_with_nothing_to_resume(tmp_path, capsys):
    clear_error(capsys, sim(tmp_path, "--resume"), "--resume")
    assert not (tmp_path / "out" / "run.json").exists()


def test_resume_with_nothing_to_resume_tune(tmp_path, capsys):
    clear_error(capsys, ["tune", "--config", "tuning/configs/tiny.toml", "--resume", "--out",
                         str(tmp_path / "t")], "--resume")


def test_unknown_files_and_names(tmp_path, capsys):
    clear_error(capsys, ["export", "--params", str(tmp_path / "missing.json")], "missing.json")
    clear_error(capsys, sim(tmp_path, "--controller", "lqr"), "lqr")
    clear_error(capsys, ["simulate", "--bogus"], "--bogus")


def test_unknown_keys_in_files(tmp_path, capsys, files):
    good, write = files
    doc = json.loads(good.read_text())
    p = write("p.json", {**doc, "unit": {"gains.mu": "-"}})  # a misspelt `units` would skip the unit check
    line = clear_error(capsys, sim(tmp_path, "--params", p), "'unit'")
    assert "allowed" in line
    clear_error(capsys, ["export", "--params", p], "'unit'")
    cfg = write("s.toml", '[params]\nproposed = 5\n[grid]\n"membrane.nu" = [1.3, 1.7, 2]\n', raw=True)
    clear_error(capsys, ["sweep", "--host-devices", "1", "--config", cfg, "--out", str(tmp_path / "s")], "params.proposed = 5")
    tune = write("t.toml", open("tuning/configs/tiny.toml").read().replace('method = "cmaes"', 'method = "annealing"'),
                 raw=True)
    # checked as written, even where --no-baseline replaces the method
    clear_error(capsys, ["tune", "--config", tune, "--no-baseline", "--out", str(tmp_path / "t")], "baseline.method")


def test_huge_sizes(tmp_path, capsys):
    line = clear_error(capsys, ["sweep", "--host-devices", "1", "--grid", "membrane.nu=1.3:1.7:1000000000",
                                "--out", str(tmp_path / "s")], "membrane.nu")
    assert "[1, 1e+08]" in line
    clear_error(capsys, ["sweep", "--host-devices", "1", "--lhs", "1e12", "--range", "membrane.nu=1.2:1.9",
                         "--out", str(tmp_path / "s")], "--lhs")


def test_inconsistent_flags_sweep_and_tune(tmp_path, capsys):
    sweep = ["sweep", "--host-devices", "1", "--grid", "membrane.nu=1.3,1.7", "--out", str(tmp_path / "s")]
    clear_error(capsys, sweep + ["--coordinator", "localhost:1234"], "--distributed")
    clear_error(capsys, sweep + ["--bench-quick"], "--bench")
    # --bench used to ignore every sweep flag given with it, --out included
    msg = clear_error(capsys, sweep + ["--bench"], "--bench runs the throughput benchmark alone")
    assert "--grid, --host-devices would be ignored" in msg, msg
    tune = ["tune", "--config", "tuning/configs/tiny.toml", "--out", str(tmp_path / "t")]
    clear_error(capsys, tune + ["--check-grad", "--resume"], "--check-grad")
    clear_error(capsys, tune + ["--stop-after", "-1"], "--stop-after")
    clear_error(capsys, tune + ["--grad-cost-ratio", "nan"], "--grad-cost-ratio")
    assert not (tmp_path / "s").exists() and not (tmp_path / "t").exists()


def test_degenerate_physical_input_sweep(tmp_path, capsys):
    sweep = ["sweep", "--host-devices", "1", "--duration", "0.05", "--grid", "membrane.nu=1.3,1.7",
             "--out", str(tmp_path / "s")]
    assert "stage travel" in clear_error(capsys, sweep + ["--x0", "0.5"], "x0 = 0.5")
    clear_error(capsys, sweep + ["--freq", "0"], "freq")
    # a swept frequency reaching 0 Hz without preload: the extreme point is refused
    clear_error(capsys, sweep[:5] + ["--grid", "reference.freq=0,0.5", "--out", str(tmp_path / "s")], "freq")
    assert not (tmp_path / "s").exists()


def test_status_thresholds(tmp_path, capsys):
    # negative, swapped, unknown or malformed --status thresholds: one line, before anything compiles
    clear_error(capsys, sim(tmp_path, "--status", "cycle_band=-1"), "cycle_band")
    clear_error(capsys, sim(tmp_path, "--status", "large_error=0.05", "--status", "cycle_band=0.1"), "swapped")
    clear_error(capsys, sim(tmp_path, "--status", "band=0.1"), "band")
    clear_error(capsys, ["sweep", "--duration", "0.05", "--grid", "membrane.nu=1.4,1.5", "--status", "contact_time=-1",
                         "--out", str(tmp_path / "s")], "contact_time")
    clear_error(capsys, ["sweep", "--duration", "0.05", "--grid", "membrane.nu=1.4,1.5", "--status", "cycle_rate",
                         "--out", str(tmp_path / "s")], "KEY=VALUE")
    assert not (tmp_path / "out").exists() and not (tmp_path / "s").exists()


@pytest.mark.parametrize("module, argv, field", [
    ("tuning.probe", ["--config", "nonexist.toml"], "nonexist.toml"),
    ("tuning.bench", ["--config", "nonexist.toml"], "nonexist.toml"),
    ("tuning.tissue.stable_share", ["--n", "4", "nope=default"], "'nope' is unknown"),
    ("tuning.compare", ["--problems", "paper", "--budget", "5"], "--budget = 5"),
])
def test_module_entry_points_keep_the_cli_contract(module, argv, field, capsys, tmp_path):
    # python -m <module>: bad input is one line "<prog>: error: ..." and exit 2, as for jaxforce <command>
    import importlib

    rc = importlib.import_module(module).main([*argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.strip() and not l.startswith(("note:", "WARNING", "jaxforce: warning"))]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"python -m {module}: error: ") and field in lines[0], lines[0]
    assert not (tmp_path / "o").exists()


def test_distributed_without_a_cluster(tmp_path, capsys, monkeypatch):
    # outside Slurm / Open MPI, --distributed without --coordinator has no cluster to join: one line, exit 2
    for var in [k for k in __import__("os").environ if k.startswith(("SLURM_", "OMPI_", "PMI_"))]:
        monkeypatch.delenv(var)
    clear_error(capsys, ["sweep", "--distributed", "--duration", "0.05", "--grid", "membrane.nu=1.4,1.5",
                         "--out", str(tmp_path / "s")], "--coordinator HOST:PORT")
    assert not (tmp_path / "s").exists()


# Every `python -m` tool parses with jaxforce's Parser: a usage error is one line too (argparse's
# own printed the whole usage block first).
MODULE_TOOLS = ["tuning.compare", "tuning.bench", "tuning.probe", "tuning.tissue.schedule",
                "tuning.tissue.stable_share", "jaxforce.sweep.bench", "experiments.gpu_sweep",
                "experiments.default_gains", "experiments.bench.ab", "experiments.bench.ablate",
                "experiments.bench.micro"]


@pytest.mark.parametrize("module", MODULE_TOOLS)
def test_module_tools_give_usage_errors_in_one_line(module, capsys, monkeypatch):
    import importlib
    import sys

    main = importlib.import_module(module).main
    monkeypatch.setattr(sys, "argv", [module, "--no-such-flag"])  # gpu_sweep reads sys.argv itself
    with pytest.raises(SystemExit) as exc:
        main()
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"python -m {module}: error: "), err
    assert "--no-such-flag" in err[0] or "required" in err[0], err


# ... and a bad value is one line and exit code 2 too, before anything is computed (these tools
# used to print a traceback, or refuse their --out only after the work).
@pytest.mark.parametrize("module, argv, words", [
    ("experiments.gpu_sweep", ["--n", "100", "--n", "0"], "--n = 0"),
    ("experiments.gpu_sweep", ["--n", "100", "--out", "FILE"], "cannot be created"),
    ("experiments.bench.ablate", ["--repeats", "0"], "--repeats = 0"),
    ("experiments.bench.micro", ["--lanes", "0"], "--lanes = 0"),
    ("experiments.default_gains", ["--out", "FILE"], "cannot be created"),
    ("jaxforce.sweep.bench", ["--out", "FILE"], "cannot be created"),
    ("tuning.bench", ["--repeats", "0"], "--repeats = 0"),
])
def test_module_tools_give_bad_values_in_one_line(module, argv, words, tmp_path, capsys):
    import importlib

    (tmp_path / "file").write_text("x")
    argv = [str(tmp_path / "file" / "sub") if a == "FILE" else a for a in argv]
    assert importlib.import_module(module).main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"python -m {module}: error: ") and words in err[0], err


@pytest.mark.parametrize("argv, field", [
    (["simulate", "--out", ""], "--out"),
    (["simulate", "--params", ""], "--params"),  # used to run the default gains
    (["sweep", "--config", ""], "--config"),  # used to be ignored
    (["experiment", "table1", "--controllers", ""], "--controllers"),  # used to run all four
    (["export", "--params", " "], "--params"),
])
def test_empty_option_values(capsys, argv, field):
    assert "an empty value" in clear_error(capsys, argv, field)


def test_empty_value_in_a_grid_list(tmp_path, capsys):
    clear_error(capsys, ["sweep", "--grid", "membrane.nu=1.2,,1.9", "--out", str(tmp_path / "s")], "an empty value")


def test_files_that_are_not_text_or_not_files(tmp_path, capsys):
    binary = tmp_path / "b.json"
    binary.write_bytes(b"\xff\xfe\x00\x81{}")
    assert "not UTF-8" in clear_error(capsys, sim(tmp_path, "--membrane", str(binary)), "b.json")
    assert "not UTF-8" in clear_error(capsys, sim(tmp_path, "--params", str(binary)), "b.json")
    assert "not UTF-8" in clear_error(capsys, ["export", "--params", str(binary)], "b.json")
    toml = tmp_path / "b.toml"
    toml.write_bytes(b"\xff\xfe\x00\x81")
    assert "not UTF-8" in clear_error(capsys, ["sweep", "--config", str(toml), "--out", str(tmp_path / "s")], "b.toml")
    folder = tmp_path / "m.json"
    folder.mkdir()
    assert "is a folder" in clear_error(capsys, sim(tmp_path, "--membrane", str(folder)), "m.json")
    assert "is a folder" in clear_error(capsys, sim(tmp_path, "--membrane", str(tmp_path)), str(tmp_path))
    (tmp_path / "soft").write_text("{}")
    assert "no .json, .toml or .yaml suffix" in clear_error(capsys, sim(tmp_path, "--membrane", str(tmp_path / "soft")),
                                                           "soft")


def test_sweep_one_parameter_file_per_controller(tmp_path, capsys, files):
    good, _ = files
    other = tmp_path / "other.json"
    p = jf.controller("proposed").default_params()
    save_params(other, "proposed", p.replace(gains=p.gains.replace(mu=5.0)))
    line = clear_error(capsys, ["sweep", "--params", str(good), "--params", f"proposed={other}", "--grid",
                                "membrane.nu=1.4,1.5", "--out", str(tmp_path / "s")], "two parameter files")
    assert "good.json" in line and "other.json" in line  # the second used to replace the first silently


@pytest.mark.parametrize("key, value", [("controllers", '"proposed"'), ("formats", '"png"'),
                                        ("heatmap", '"membrane.nu"')])
def test_sweep_config_string_for_a_list(tmp_path, capsys, key, value):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'{key} = {value}\n[grid]\n"membrane.nu" = [1.4, 1.5, 2]\n')
    assert "is a string; allowed: a list" in clear_error(capsys, ["sweep", "--config", str(cfg), "--out",
                                                                  str(tmp_path / "s")], key)
