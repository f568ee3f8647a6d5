"""`jaxforce sweep` through the CLI's main() in-process: every class of bad input is exit 2 with one line
naming the field, before anything compiles; and one tiny sweep end to end (--json, formats, one-axis plot)."""

from __future__ import annotations

import json

import pytest

from jaxforce.cli import main

# --host-devices 1: main() must not split the CPU of this test process (other tests count chunks).
BASE = ["sweep", "--host-devices", "1", "--grid", "membrane.nu=1.3,1.7", "--duration", "0.02", "--no-progress"]


def _write(path, text):
    path.write_text(text)
    return str(path)


@pytest.fixture
def files(tmp_path):
    return {
        "params_str": _write(tmp_path / "p.json", '{"controller": "proposed", "params": {"gains": {"mu": "ten"}}}'),
        "membrane_str": _write(tmp_path / "m.json", '{"lam": 2e4, "gamma": "soft", "nu": 1.5}'),
        "grid_str": _write(tmp_path / "g.toml", '[grid]\n"membrane.nu" = ["a", 1.9, 4]\n'),
        "values_str": _write(tmp_path / "v.toml", '[grid]\n"membrane.nu" = {values = [1.3, "x"]}\n'),
        "grid_empty": _write(tmp_path / "e.toml", 'duration = 0.02\n[grid]\n'),
        "values_empty": _write(tmp_path / "ve.toml", '[grid]\n"membrane.nu" = {values = []}\n'),
        "ranges_empty": _write(tmp_path / "r.toml", '[sample]\nmethod = "lhs"\nn = 4\n[sample.ranges]\n'),
        "threshold_str": _write(tmp_path / "t.toml", 'threshold = "tight"\n[grid]\n"membrane.nu" = [1.2, 1.9, 2]\n'),
    }


@pytest.mark.parametrize(
    "extra, match",
    [
        # string for number
        (["--params", "{params_str}"], "params.gains.mu = 'ten' is not a number"),
        (["--membrane", "{membrane_str}"], "gamma = 'soft' is not a number"),
        (["--config", "{grid_str}"], r"grid.membrane.nu.* = 'a' is not a number"),
        (["--config", "{values_str}"], r"grid.membrane.nu.values = 'x' is not a number"),
        (["--config", "{threshold_str}"], "SweepConfig.threshold = 'tight' is not a number"),
        (["--grid", "plant.m=a:b:3"], "'a' is not a number"),
        # empty list
        (["--config", "{grid_empty}"], r"\[grid\] is empty"),
        (["--config", "{values_empty}"], "no values"),
        (["--config", "{ranges_empty}"], r"\[sample.ranges\] is empty"),
        (["--grid", "plant.m=,"], "empty grid axis"),
        (["--controllers", ","], "has an empty name"),
        (["--controllers", "proposed,,wo_smc"], "has an empty name"),
        (["--grid", "membrane.nu=1.2:1.9:1"], "one point from 1.2 to 1.9 would drop 1.9"),
        (["--metric", "thm1_fraction"], "metric = 'thm1_fraction' is not one of"),
        # out of range
        (["--threshold", "-1"], r"threshold = -1 is outside the allowed range \(0, inf\)"),
        (["--host-devices", "0"], r"--host-devices = 0 is outside the allowed range \[1, 4096\]"),
        (["--grid", "membrane.a_hc=-1:5:3"], r"membrane.a_hc = -1 is outside the allowed range \[0, inf\)"),
        (["--lhs", "2", "--range", "membrane.a_hc=-1:100"], r"range membrane.a_hc = -1:100 reaches outside the physical range \[0, inf\)"),
        (["--dpi", "0"], "dpi"),
        (["--format", "png,jpg"], "formats = 'jpg' is not one of"),
        # memory: say what to do, never "at most 0"
        # (in-process, the sweep runs on the devices this worker's JAX started with: 1, or 2 host devices
        # when an earlier test started it so; a chunk is a multiple of the device count)
        (["--memory-limit", "1000"], r"(one point alone|one point on each of the 2 host devices) does not fit: "
                                     r"shorten --duration, or raise --memory-limit"),
        (["--memory-limit", "20000", "--refuse-large"],
         r"set --chunk-size to at most 1, or drop --refuse-large|one point on each of the 2 host devices does not fit"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(files, tmp_path, capsys, extra, match):
    import re

    argv = BASE + [a.format(**files) for a in extra] + ["--out", str(tmp_path / "out")]
    if "--config" in extra:  # the config gives the grid
        argv = ["sweep", "--host-devices", "1", "--no-progress"] + [a.format(**files) for a in extra] + ["--out", str(tmp_path / "out")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jaxforce sweep: error: "), err
    assert re.search(match, err[0]), err[0]
    assert not (tmp_path / "out" / "points.csv").exists()


def test_membrane_file_is_read_as_simulate_reads_it(tmp_path):
    import jaxforce as jf

    path = _write(tmp_path / "m.toml", "lam = 3.0e4\ngamma = 9.0e5\nnu = 1.4\n")
    p = jf.plan_sweep(jf.SweepConfig(membrane=path, grid=(jf.Axis("plant.m", (0.1, 0.2)),)))
    assert (p.world.membrane.lam, p.world.membrane.gamma, p.world.membrane.nu) == (3.0e4, 9.0e5, 1.4)


def test_one_axis_sweep_json_formats_and_lines(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["sweep", "--host-devices", "1", "--controllers", "proposed", "--grid", "params.gains.beta=-1000,1000", "--duration", "0.02",
            "--no-progress", "--json", "--format", "png,svg", "--dpi", "60", "--out", str(out)]
    assert main(argv) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)  # stdout is the JSON document alone
    s = doc["summary"]["proposed"]
    assert doc["n_points"] == 2 and doc["axes"] == ["params.gains.beta"]
    assert s["n_not_hurwitz"] == 1 and s["n_pass"] <= 1  # the non-Hurwitz point never passes
    assert "WARNING" in cap.err and "fail Property 1" in cap.err
    assert {f.rsplit("/", 1)[-1] for f in doc["files"]} >= {"lines_maxae.png", "lines_maxae.svg", "points.csv"}
    assert (out / "lines_maxae.png").stat().st_size > 0 and (out / "lines_maxae.svg").read_text().startswith("<?xml")
