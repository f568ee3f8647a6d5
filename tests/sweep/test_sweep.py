"""Tests of jaxforce.sweep: sharding, chunking, per-point status, resume, CSV, bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

import jaxforce as jf
from jaxforce import sweep as S

from tests.helpers import ATOL, RTOL

DURATION = 0.2
# 8 points: a tiny mass (RK4 blows up: a deliberately unstable point), a non-Hurwitz integral gain, two exponents.
GRID = ("plant.m=1e-6,0.1", "params.gains.beta=-1000,1000", "membrane.nu=1.3:1.7:2")


def _config(chunk_size: int, **kw) -> S.SweepConfig:
    return S.SweepConfig(duration=DURATION, grid=tuple(S.parse_axis(g) for g in GRID), chunk_size=chunk_size, **kw)


@pytest.fixture(scope="module")
def table_chunk3():
    return S.run_sweep(_config(3), progress=False).table


@pytest.fixture(scope="module")
def table_whole():
    return S.run_sweep(_config(64), progress=False).table


def _assert_tables_equal(a, b, rtol=RTOL, atol=ATOL):
    assert list(a) == list(b)
    for k in a:
        if a[k].dtype.kind == "f":
            np.testing.assert_allclose(a[k], b[k], rtol=rtol, atol=atol, equal_nan=True, err_msg=k)
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_design_is_grid_product():
    d = S.build_design(_config(4))
    assert d.names == ("plant.m", "params.gains.beta", "membrane.nu")
    assert d.values.shape == (8, 3)
    assert len({tuple(r) for r in d.values}) == 8
    assert np.all(d.seeds == 0)


def test_chunked_equals_unchunked(table_chunk3, table_whole):
    _assert_tables_equal(table_chunk3, table_whole)


def test_unstable_point_flagged_and_excluded(table_whole):
    t = table_whole
    bad = t["plant.m"] < 1e-3
    assert np.all(t["status"][bad] == "diverged")
    assert np.all(t["status_step"][bad] >= 0)
    assert np.all(t["reason"][bad] == "non-finite state")
    assert np.all(np.isnan(t["maxae"][bad]))
    assert np.all(np.isfinite(t["maxae"][~bad]))  # diagnosed (not diverged) runs keep their metrics
    ok = t["status"] == "ok"
    assert np.all(t["status_step"][ok] == -1) and np.all(t["status_step"][~ok] >= 0)
    s = S.summarize(t, "maxae", 0.02)["proposed"]
    assert (s["n_points"], s["n_diverged"]) == (8, 4)
    assert s["n_ok"] == ok.sum() and s["n_failed"] == 8 - ok.sum() and s["n_diagnosed"] == s["n_failed"] - 4
    assert sum(s["status"].values()) == 8 and s["status"]["non-finite state"] == 4
    assert sorted(s["failed_points"]) == sorted(t["point"][~ok].tolist())
    st = s["stats"]["maxae"]
    assert st["n"] == 4  # every run that did not diverge
    np.testing.assert_allclose(st["mean"], np.mean(t["maxae"][~bad]))
    np.testing.assert_allclose(st["worst"], np.max(t["maxae"][~bad]))
    # A pass needs status ok and gains that pass Property 1 (beta = -1000 does not).
    expect = np.sum(ok & (t["params.gains.beta"] > 0) & (t["maxae"] <= 0.02)) / 8
    assert s["pass_rate"] == pytest.approx(expect)
    assert s["n_not_hurwitz"] == 4 and "fail Property 1" in S.format_summary({"proposed": s})


def test_summary_gives_the_pass_rate_per_grid_value(table_whole):
    # a grid crossed with other axes: each value's pass rate over the rows that take it (here the tiny
    # mass diverges on every row it has, so plant.m = 1e-6 passes nothing)
    t = table_whole
    s = S.summarize(t, "maxae", 0.02, by=("plant.m", "membrane.nu", "not.a.column"))["proposed"]
    rows = s["by_axis"]["plant.m"]
    assert [q["value"] for q in rows] == [1e-6, 0.1] and [q["n_points"] for q in rows] == [4, 4]
    assert rows[0]["n_pass"] == 0 and rows[0]["status"]["non-finite state"] == 4
    from jaxforce.sweep.table import passed

    ps = passed(t, "maxae", 0.02)
    for q in rows + s["by_axis"]["membrane.nu"]:
        axis = "plant.m" if q in rows else "membrane.nu"
        sel = t[axis] == q["value"]
        assert q["n_pass"] == int(ps[sel].sum()) and q["pass_rate"] == pytest.approx(ps[sel].mean())
    assert sum(q["n_pass"] for q in rows) == s["n_pass"] and "not.a.column" not in s["by_axis"]
    assert "pass rate by plant.m" in S.format_summary({"proposed": s})
    # one axis alone (a value per point) is not broken down
    assert "by_axis" not in S.summarize({k: v[:2] for k, v in t.items()}, by=("plant.m",))["proposed"]


def test_hurwitz_column(table_whole):
    t = table_whole
    np.testing.assert_array_equal(t["hurwitz"], (t["params.gains.beta"] > 0).astype(int))


def test_resume_skips_finished_chunks(tmp_path, table_chunk3):
    cfg = _config(3)
    r1 = S.run_sweep(cfg, tmp_path, progress=False)
    assert (r1.n_computed, r1.n_reused) == (3, 0)
    chunks = sorted((tmp_path / "chunks").glob("proposed-*.npz"))
    assert len(chunks) == 3
    stamp = {c.name: c.stat().st_mtime_ns for c in chunks}
    chunks[1].unlink()  # an interrupted run: the second chunk never got written
    r2 = S.run_sweep(cfg, tmp_path, progress=False)
    assert (r2.n_computed, r2.n_reused) == (1, 2)
    for c in (chunks[0], chunks[2]):
        assert c.stat().st_mtime_ns == stamp[c.name]
    _assert_tables_equal(r2.table, table_chunk3)
    r3 = S.run_sweep(cfg, tmp_path, progress=False)
    assert (r3.n_computed, r3.n_reused) == (0, 3)
    # A chunk written before a metric existed (here: without maxae_t) is recomputed, not read with a gap.
    with np.load(chunks[0]) as z:
        old = {k: z[k] for k in z.files if k != "maxae_t"}
    np.savez(chunks[0], **old)
    r3b = S.run_sweep(cfg, tmp_path, progress=False)
    assert (r3b.n_computed, r3b.n_reused) == (1, 2)
    _assert_tables_equal(r3b.table, table_chunk3)
    # A different sweep in the same folder does not reuse these chunks.
    r4 = S.run_sweep(_config(3, seed=1), tmp_path, progress=False, write_outputs=False)
    assert r4.n_reused == 0
    for name in ("points.csv", "points.npz", "summary.json", "manifest.json", "heatmap_maxae.png"):
        assert (tmp_path / name).is_file(), name
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["config"]["duration"] == DURATION and man["versions"]["devices"]


def test_csv_round_trip(tmp_path, table_whole):
    S.write_csv(tmp_path / "points.csv", table_whole)
    back = S.read_csv(tmp_path / "points.csv")
    _assert_tables_equal(back, table_whole, rtol=0, atol=0)
    S.save_npz(tmp_path / "points.npz", table_whole)
    _assert_tables_equal(S.load_table(tmp_path / "points.npz"), table_whole, rtol=0, atol=0)


SHARDED = r"""
import sys
import numpy as np
from jaxforce.cli.main import main
rc = main(sys.argv[1:])
import jax
assert len(jax.devices()) == 2, jax.devices()
sys.exit(rc)
"""


def test_sharded_two_host_devices_equals_unsharded(tmp_path, table_chunk3):
    # Chunks of 3 are padded to 4 for two devices; the result must not change.
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    args = ["sweep", "--host-devices", "2", "--duration", str(DURATION), "--chunk-size", "3",
            "--out", str(tmp_path), "--no-progress"]
    for g in GRID:
        args += ["--grid", g]
    proc = subprocess.run([sys.executable, "-c", SHARDED, *args], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "over 2 device(s)" in proc.stderr
    sharded = S.load_table(tmp_path / "points.npz")
    _assert_tables_equal(sharded, table_chunk3, rtol=1e-9, atol=1e-12)


def test_side_by_side_controllers(tmp_path):
    cfg = S.SweepConfig(controllers=("proposed", "pid_dob"), duration=0.05, chunk_size=4,
                        grid=(S.parse_axis("params.b_nominal=0.15,0.25"), S.parse_axis("membrane.nu=1.3,1.7")))
    r = S.run_sweep(cfg, tmp_path, progress=False)
    t = r.table
    assert t["controller"].tolist() == ["proposed"] * 4 + ["pid_dob"] * 4
    np.testing.assert_array_equal(t["hurwitz"], [1] * 4 + [-1] * 4)  # PID+DOB has no (mu, alpha, beta)
    assert set(r.summary) == {"proposed", "pid_dob"}
    assert (tmp_path / "heatmap_maxae.png").stat().st_size > 0
    assert "pid_dob" in (tmp_path / "summary.txt").read_text()


def test_random_and_lhs_designs():
    rs = (S.Range("params.b_hat", 0.1, 0.4), S.Range("membrane.lam", 5e3, 1e5, log=True))
    d = S.build_design(S.SweepConfig(sampler="lhs", n_samples=16, ranges=rs))
    assert d.values.shape == (16, 2)
    u = (d.values[:, 0] - 0.1) / 0.3
    assert sorted(np.floor(u * 16).astype(int)) == list(range(16))  # one point per stratum
    assert np.all((d.values[:, 1] >= 5e3) & (d.values[:, 1] <= 1e5))
    d2 = S.build_design(S.SweepConfig(sampler="random", n_samples=5, ranges=rs, grid=(S.parse_axis("seed=0:2:3"),)))
    assert d2.values.shape == (15, 2) and d2.names == ("params.b_hat", "membrane.lam")
    np.testing.assert_array_equal(d2.seeds, np.repeat([0, 1, 2], 5))


def test_derived_axes():
    w, p, ref = jf.world(), jf.controller("proposed").default_params(), jf.sinusoid(0.5)
    names = ["membrane.thickness", "membrane.a_hc", "plant.friction.level", "drive.u_dz", "ctrl.b_hat", "freq"]
    targets = [S.resolve(S.canonical(n), w, ref, {"proposed": p}) for n in names]
    assert [t.name for t in targets][3:] == ["plant.drive.u_dz", "params.b_hat", "reference.freq"]
    w2, p2, ref2, _ = S.apply_point(targets, [2.0, 20.0, 3.0, 0.5, 0.15, 1.0], w, p, ref, 0.0)
    two = jf.membrane("two_layer")
    # a_hc is applied first (gamma = 1.5 * 20 * 2e4 = 6e5), then the thickness doubles both: the two-layer preset.
    assert (w2.membrane.lam, w2.membrane.gamma) == (two.lam, two.gamma)
    assert (w2.plant.friction.F_c, w2.plant.friction.F_s) == pytest.approx((0.15, 0.24))
    assert w2.plant.drive.u_dz == 0.5 and p2.b_hat == 0.15 and ref2.freq == 1.0


def test_nominal_b_follows_the_controller():
    w, ref = jf.world(), jf.sinusoid(0.5)
    pp, pd = jf.controller("proposed").default_params(), jf.controller("pid_dob").default_params()
    t = S.resolve("params.b_nominal", w, ref, {"proposed": pp, "pid_dob": pd})
    assert S.apply_point([t], [0.3], w, pp, ref, 0.0)[1].b_hat == 0.3
    assert S.apply_point([t], [0.3], w, pd, ref, 0.0)[1].b_n == 0.3


def test_config_from_toml(tmp_path):
    (tmp_path / "s.toml").write_text(
        'controllers = ["proposed", "wo_smc"]\nduration = 0.5\nthreshold = 0.01\nheatmap = ["membrane.nu", "membrane.lam"]\n'
        '[grid]\n"membrane.nu" = [1.2, 1.9, 8]\n"membrane.lam" = {lo = 5e3, hi = 1e5, n = 4, log = true}\n'
        '[sample]\nmethod = "lhs"\nn = 3\n[sample.ranges]\n"params.b_hat" = [0.1, 0.3]\n'
    )
    cfg = S.load_config(tmp_path / "s.toml", chunk_size=7)
    assert cfg.controllers == ("proposed", "wo_smc") and cfg.chunk_size == 7 and cfg.threshold == 0.01
    p = S.plan(cfg)
    assert p.design.n == 8 * 4 * 3 and p.design.log == (False, True, False)
    assert p.chunk_size == 7


def test_status_thresholds_from_toml_and_flags_reach_the_runs(tmp_path, table_whole):
    # [status] in the file, single fields replaced by --status flags (the CLI's overrides["status"])
    (tmp_path / "s.toml").write_text('duration = 0.2\n[grid]\n"membrane.nu" = [1.3, 1.7, 2]\n'
                                     '[status]\ncycle_band = 0.05\ncycle_rate = 1e6\n')
    cfg = S.load_config(tmp_path / "s.toml", status={"cycle_band": 0.005, "large_error": 0.01})
    assert cfg.status == jf.StatusThresholds(cycle_band=0.005, cycle_rate=1e6, large_error=0.01)
    assert cfg.as_dict()["status"]["large_error"] == 0.01  # recorded in the run folder's config
    p = S.plan(cfg)
    assert p.options.status == cfg.status
    # MaxAE above 1 % of the 0.2 N peak is large_error with these thresholds (and no limit cycle can be counted);
    # with the defaults the same runs (MaxAE 3-5 mN) are not
    t = S.run_sweep(p, progress=False).table
    assert set(t["status"]) == {"large_error"} and np.all(t["maxae"] > 0.002)
    base = table_whole["status"][(table_whole["plant.m"] == 0.1) & (table_whole["params.gains.beta"] == 1000)]
    assert len(base) == 2 and "large_error" not in set(base)
    with pytest.raises(jf.ParameterError, match=r"s.toml: \[status\] with --status: unknown status threshold\(s\) \['band'\]"):
        S.load_config(tmp_path / "s.toml", status={"band": 0.1})
    with pytest.raises(jf.ParameterError, match=r"StatusThresholds.saturation_share = -1 is outside"):
        S.load_config(tmp_path / "s.toml", status={"saturation_share": -1.0})


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(grid=("membrane.nu=1.9:1.2:4",)), "inverted range"),
        (dict(grid=("membrane.nu=1.5:1.5:4",)), "empty range"),
        (dict(grid=("membrane.nu=1.2:1.9:0",)), "number of points"),
        (dict(grid=("membrane.lam=0:1e5:4:log",)), "positive bounds"),
        (dict(grid=("membrane.stiffness=1:2:3",)), "unknown parameter"),
        (dict(grid=("planet.m=1:2:3",)), "unknown parameter"),
        (dict(grid=("params.no_such_gain=1:2:3",)), "controller 'proposed' cannot take it"),
        (dict(grid=("params.b_nominal=0.1:0.3:2",), controllers=("proposed", "mfitsmc")), "has no nominal b"),
        (dict(grid=("params.b_hat=0.1:0.3:2",), controllers=("pid_dob",)), "controller 'pid_dob' cannot take it"),
        (dict(grid=("plant.friction.model=1:2:2",)), "structure"),
        (dict(grid=("params.q=1:2:2",)), "only scalar fields"),
        (dict(grid=("plant.m=-1:0.1:3",)), "Plant.m"),
        (dict(grid=("membrane.nu=1.2:1.9:2", "membrane.nu=1.2:1.9:3")), "appears twice"),
        (dict(grid=("membrane.a_hc=5:100:3", "membrane.gamma=1e5:1e6:2")), "a_hc sets gamma"),
        (dict(grid=("seed=0.5,1",)), "seed values"),
        (dict(ranges=(S.Range("membrane.nu", 1.2, 1.9),)), "no sampler"),
        (dict(sampler="lhs", n_samples=4), "needs at least one --range"),
        (dict(sampler="random", n_samples=0, ranges=(S.Range("membrane.nu", 1.2, 1.9),)), "number of points"),
        (dict(controllers=("nope",)), "controller 'nope' is unknown"),
        (dict(dtype="float32"), "jax_enable_x64"),
        (dict(chunk_size=0), "chunk_size"),
        (dict(chunk_size=4096, memory_limit=1e6, too_large="refuse"), "set --chunk-size to at most 7"),
        (dict(memory_limit=1e3), "one point alone does not fit"),
        (dict(grid=("membrane.nu=0.8:1.5:3",)), r"membrane.nu = 0.8 is outside the allowed range \(1, 5\]"),
        (dict(grid=("membrane.a_hc=-5:100:3",)), r"membrane.a_hc = -5 is outside"),
        (dict(grid=("membrane.lam=0,1e4",)), r"membrane.lam = 0 is outside"),
        # a sampled range is judged whole, not by the points one draw hits (2 points rarely reach nu < 1)
        (dict(sampler="lhs", n_samples=2, ranges=(S.Range("membrane.nu", 0.99, 1.9),)),
         r"range membrane.nu = 0.99:1.9 reaches outside the physical range \(1, 5\]"),
        (dict(sampler="random", n_samples=2, ranges=(S.Range("membrane.a_hc", -0.1, 100.0),)),
         r"range membrane.a_hc = -0.1:100 reaches outside the physical range \[0, inf\)"),
        # ... and at its ends where the world sets the limit (these ran: a draw of 2 missed the bad end)
        (dict(sampler="lhs", n_samples=2, grid=("membrane.nu=1.2:1.9:2",), ranges=(S.Range("plant.m", -0.01, 1.0),)),
         r"plant.m=-0.01\) for 'proposed': Plant.m = -0.01 is outside the allowed range \(0, inf\)"),
        (dict(sampler="lhs", n_samples=2, ranges=(S.Range("sensors.force_noise", 0.0, 1.02),)),
         r"Sensors.force_noise = 1.02 is outside the allowed range \[0, 1\]"),
        (dict(sampler="lhs", n_samples=2, ranges=(S.Range("x0", 0.0, 0.0105),)), r"x0 = 0.0105 m is outside the stage"),
        (dict(world={"a": 1}), r"SweepConfig.world = \{'a': 1\}; allowed: a world preset name"),  # was a TypeError
        (dict(membrane=5), r"SweepConfig.membrane = 5; allowed: a membrane preset name or a JSON/TOML file"),
        (dict(threshold=-1), r"SweepConfig.threshold = -1 is outside the allowed range \(0, inf\)"),
        (dict(threshold="0.02"), "SweepConfig.threshold = '0.02' is not a number"),
        (dict(duration="5"), "SweepConfig.duration = '5' is not a number"),
        (dict(grid=()), "the design is empty"),
        (dict(formats=("png", "jpg")), "formats"),
        (dict(heatmap=("membrane.nu", "plant.c")), "not an axis"),
    ],
)
def test_bad_input_raises_before_compiling(kw, match):
    kw = dict(kw)
    grid = kw.pop("grid", ("membrane.nu=1.2:1.9:4", "plant.m=0.05:0.2:4"))
    with pytest.raises(jf.ParameterError, match=match):
        cfg = S.SweepConfig(grid=tuple(S.parse_axis(g) for g in grid), **kw)
        S.plan(cfg)


def test_bad_ranges_raise():
    with pytest.raises(jf.ParameterError, match="inverted range"):
        S.Range("membrane.nu", 1.9, 1.2)
    with pytest.raises(jf.ParameterError, match="empty range"):
        S.Range("membrane.nu", 1.2, 1.2)
    with pytest.raises(jf.ParameterError, match="expected PATH"):
        S.parse_axis("membrane.nu")
    with pytest.raises(jf.ParameterError, match="not a number"):
        S.parse_axis("membrane.nu=a:b:3")
    with pytest.raises(jf.ParameterError, match="empty grid axis"):
        S.parse_axis("membrane.nu=,")
    with pytest.raises(jf.ParameterError, match=r"grid axis 'membrane.nu' value = 'x' is not a number"):
        S.Axis("membrane.nu", ("x",))


def test_chunk_shrinks_to_fit_memory():
    bpp = S.bytes_per_point(5000, 8)  # 5 s at Ts = 1 ms, float64
    cfg = S.SweepConfig(grid=(S.parse_axis("membrane.nu=1.2:1.9:64"),), chunk_size=64, memory_limit=10.5 * bpp)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        p = S.plan(cfg)
    assert p.chunk_size == 10
    assert any("shrunk to 10" in str(x.message) for x in w) and p.notes
    # split over 3 host devices (one memory): the chunk that runs is a multiple of 3 and still fits
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p3 = S.plan(cfg, n_devices=3)
        assert p3.chunk_size == 9 and p3.chunk_size * bpp <= cfg.memory_limit
        # an asked chunk that rounds up past the limit is shrunk (or refused), not run over it
        small = S.SweepConfig(grid=cfg.grid, chunk_size=10, memory_limit=10.5 * bpp)
        assert S.plan(small, n_devices=3).chunk_size == 9
    with pytest.raises(jf.ParameterError, match="at most 9"):
        S.plan(S.SweepConfig(grid=cfg.grid, chunk_size=10, memory_limit=10.5 * bpp, too_large="refuse"), n_devices=3)


def test_cli_list_and_bad_input(capsys):
    from jaxforce.cli import main

    assert main(["sweep", "--list-params"]) == 0
    out = capsys.readouterr().out
    assert "membrane.a_hc" in out and "params.b_hat" in out and "plant.drive.u_dz" in out
    assert main(["sweep", "--grid", "membrane.nu=2:1:3", "--out", "unused"]) == 2
    assert "inverted range" in capsys.readouterr().err



@pytest.mark.slow  # seven fresh compiles in subprocesses: minutes on 2 cores
def test_sweep_bench_reports_the_median_run(tmp_path):
    from jaxforce.sweep import bench as sweep_bench

    runs = [{"sims_per_s": v, "run": i} for i, v in enumerate((300.0, 100.0, 200.0))] + [{"error": "boom"}]
    med = sweep_bench._median_run(runs)
    assert med["run"] == 2 and med["sims_per_s"] == 200.0
    assert med["sims_per_s_runs"] == [300.0, 100.0, 200.0] and (med["sims_per_s_min"], med["sims_per_s_max"]) == (100.0, 300.0)
    assert med["n_runs"] == 4 and med["n_failed_runs"] == 1
    # End to end on a tiny size: every target configuration once, one scaling point.
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    cmd = [sys.executable, "-m", "jaxforce.sweep.bench", "--quick", "--n", "16", "--repeats", "1", "--sizes", "4",
           "--out", str(tmp_path)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)  # 7 fresh compiles
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads((tmp_path / "sweep_bench.json").read_text())
    from jaxforce._xla.flags import cpu_has_avx512

    wide = cpu_has_avx512()  # then the two float64 sweeps also run with XLA's default vector width
    assert len(rep["targets"]) == (7 if wide else 5) and len(rep["scaling"]) == 1
    assert len(rep["vector_width_ratio"]) == (2 if wide else 0)
    assert all(r["rounds"] and r["median"] > 0 and r["auto"] == "512" for r in rep["vector_width_ratio"])
    # Diagnosed runs (e.g. large_error in the box's damped corner) are counted, none diverges.
    assert all(t["n"] == 16 and t["n_diverged"] == 0 and t["n_runs"] == 1
               for t in rep["targets"])
    assert "median over 1 round(s)" in proc.stdout


def test_toml_log_must_be_a_boolean_and_membrane_nu_above_one(tmp_path, capsys):
    # `log = "no"` used to be read as truthy (a geometric axis); a membrane file with nu <= 1 used to run
    for bad in ('"no"', "1"):
        with pytest.raises(jf.ParameterError, match=r"log = .*allowed: true or false"):
            S.config_from_dict({"sample": {"method": "lhs", "n": 4,
                                           "ranges": {"membrane.lam": {"lo": 5e3, "hi": 1e5, "log": eval(bad)}}}})
    with pytest.raises(jf.ParameterError, match=r"Membrane.nu = 0.9 is outside the allowed range \(1, 5\]"):
        jf.Membrane(lam=1e4, gamma=1e2, nu=0.9)
    from jaxforce.cli import main

    (tmp_path / "m.json").write_text('{"lam": 1e4, "gamma": 100, "nu": 0.9}')
    assert main(["sweep", "--grid", "membrane.lam=5e3,1e4", "--membrane", str(tmp_path / "m.json"),
                 "--duration", "0.05", "--out", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "nu" in err and "(1, 5]" in err and not (tmp_path / "never").exists()


def test_a_rerun_with_another_metric_drops_the_old_figures(tmp_path):
    # the figures derive from the chunks: a rerun with another pass metric reuses every chunk and must not
    # leave the old metric's heatmap (with the old criterion's contour) beside the new one
    from jaxforce.cli import main

    argv = ["sweep", "--grid", "membrane.nu=1.3:1.7:2", "--grid", "membrane.lam=1e4,2e4", "--duration", "0.05",
            "--out", str(tmp_path)]
    assert main(argv) == 0
    old = sorted(p.name for p in tmp_path.glob("heatmap_*"))
    assert old and all("maxae_pct" not in n for n in old)
    assert main(argv + ["--metric", "maxae_pct", "--threshold", "10"]) == 0
    new = sorted(p.name for p in tmp_path.glob("heatmap_*"))
    assert new and all("maxae_pct" in n for n in new), new
    with pytest.raises(jf.ParameterError, match="the same axis twice"):
        S.SweepConfig(grid=_config(3).grid, heatmap=("membrane.nu", "membrane.nu")).check()


def test_small_messages_name_their_source(tmp_path):
    # a --status value is named as a flag, not as the config's [status]; a folder without points.npz is one
    # ParameterError; seed values print as numbers (sweep audit)
    with pytest.raises(jf.ParameterError, match=r"^--status.cycle_band = nan must be a finite number"):
        S.config_from_dict({"grid": {"membrane.nu": [1.2, 1.9, 2]}}, status={"cycle_band": float("nan")})
    with pytest.raises(jf.ParameterError, match=r"config: \[status\] with --status"):
        S.config_from_dict({"grid": {"membrane.nu": [1.2, 1.9, 2]}, "status": {"cycle_rate": 1.0}},
                           status={"cycle_band": float("nan")})
    with pytest.raises(jf.ParameterError, match="no such file"):
        S.load_table(tmp_path)
    with pytest.raises(jf.ParameterError, match=r"got \[0.0, 1.5, 3.0\]"):
        S.build_design(S.SweepConfig(grid=(S.parse_axis("seed=0:3:3"),)))


def test_a_design_too_large_for_memory_is_refused_before_it_is_built(monkeypatch):
    # the 1e8-point table used to be built (11 s) before the memory check refused it
    from jaxforce.sweep import design as D

    def never(*a, **k):
        raise AssertionError("the point table was built before the size check")

    monkeypatch.setattr(D.np, "meshgrid", never)
    cfg = S.SweepConfig(grid=(S.parse_axis("membrane.nu=1.4:1.6:10000"), S.parse_axis("membrane.lam=5e3:6e3:10000")))
    def refuse(n):
        raise jf.ParameterError(f"{n} points")

    with pytest.raises(jf.ParameterError, match="100000000 points"):
        D.build_design(cfg, check_size=refuse)


def test_a_point_count_given_as_a_string_is_refused_outside_the_cli():
    # a TOML "2" used to be parsed as 2; the CLI's LO:HI:N text still is
    with pytest.raises(jf.ParameterError, match="= '2': the number of points must be an integer"):
        S.Axis.linspace("membrane.nu", 1.2, 1.9, "2")
    assert len(S.parse_axis("membrane.nu=1.2:1.9:2").values) == 2


def test_a_config_naming_a_controller_twice_is_refused(tmp_path):
    cfg = tmp_path / "c.toml"  # used to sweep the controller twice
    cfg.write_text('controllers = ["proposed", "proposed"]\n[grid]\n"membrane.nu" = [1.4, 1.5, 2]\n')
    with pytest.raises(jf.ParameterError, match="controllers = \\['proposed', 'proposed'\\] names 'proposed' more"):
        S.load_config(cfg)


@pytest.mark.parametrize("data, words", [
    ({"grid": 5}, "grid = 5 must be a table [grid] of axes"),  # used to say that [grid] is empty
    ({"grid": {}}, "[grid] is empty"),
    ({"sample": {"n": 4, "ranges": 3}}, "sample.ranges = 3 must be a table [sample.ranges]"),
    ({"sample": {"n": 4, "ranges": {}}}, "[sample.ranges] is empty"),
])
def test_a_grid_or_ranges_that_is_not_a_table_is_named_as_such(data, words):
    with pytest.raises(jf.ParameterError) as e:
        S.config_from_dict(data, where="c.toml")
    assert words in str(e.value) and str(e.value).startswith("c.toml: ")


def test_a_bad_sample_count_in_toml_names_the_toml_field():
    # used to be named --lhs / --random, flags the user never gave
    with pytest.raises(jf.ParameterError, match=r"^c.toml: sample.n = 0: the number of points must be an integer"):
        S.config_from_dict({"sample": {"method": "lhs", "n": 0, "ranges": {"membrane.nu": [1.2, 1.9]}}}, where="c.toml")
    with pytest.raises(jf.ParameterError, match=r"^c.toml: \[sample\] has no n"):
        S.config_from_dict({"sample": {"ranges": {"membrane.nu": [1.2, 1.9]}}}, where="c.toml")
    # the CLI's --lhs N supplies a missing n
    cfg = S.config_from_dict({"sample": {"ranges": {"membrane.nu": [1.2, 1.9]}}}, where="c.toml", n_samples=4,
                             sampler="lhs")
    assert (cfg.n_samples, cfg.sampler) == (4, "lhs")


def test_sweep_bench_passes_out_and_otherwise_keeps_the_benchmarks_folder(monkeypatch):
    from jaxforce.cli.main import main
    from jaxforce.sweep import bench as sweep_bench

    seen = []
    monkeypatch.setattr(sweep_bench, "main", lambda argv: seen.append(argv) or 0)
    assert main(["sweep", "--bench"]) == 0 and main(["sweep", "--bench", "--bench-quick", "--out", "/tmp/b"]) == 0
    assert seen == [[], ["--quick", "--out", "/tmp/b"]]  # [] : sweep_bench's own default, runs/sweep_bench
