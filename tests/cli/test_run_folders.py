"""The one overwrite and resume policy (jaxforce.rundir) for `jaxforce sweep` and `jaxforce tune`, through
the CLI's main() in-process: another config in the folder is refused unless --force, --force starts afresh,
--resume with nothing to resume and --force --resume are exit 2 with one line."""

from __future__ import annotations

import json

from jaxforce.cli import main

SWEEP = ["sweep", "--host-devices", "1", "--grid", "membrane.nu=1.3,1.7", "--duration", "0.02", "--no-progress",
         "--json"]
TUNE = ["tune", "--config", "tuning/configs/tiny.toml", "--quiet", "--no-baseline"]


def _error(capsys, argv) -> str:
    assert main(argv) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def _record(out) -> dict:
    return json.loads((out / "run.json").read_text())


def test_sweep_refuses_another_config_force_starts_afresh(tmp_path, capsys):
    out = tmp_path / "s"
    argv = SWEEP + ["--out", str(out)]
    assert main(argv) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["n_computed_chunks"] == 1 and first["n_reused_chunks"] == 0
    fp, stamp = _record(out)["fingerprint"], (out / "points.csv").stat().st_mtime_ns
    assert main(argv) == 0  # same config: resumed by default, nothing recomputed
    assert json.loads(capsys.readouterr().out)["n_reused_chunks"] == 1
    line = _error(capsys, argv + ["--seed", "1"])
    assert repr(str(out)) in line and "seed: 0 -> 1" in line and "--force" in line
    assert _record(out)["fingerprint"] == fp and (out / "points.csv").stat().st_mtime_ns >= stamp
    # a new pass threshold changes no simulated number: the chunks are reused
    assert main(argv + ["--threshold", "0.5"]) == 0
    assert json.loads(capsys.readouterr().out)["n_reused_chunks"] == 1
    assert main(argv + ["--seed", "1", "--force"]) == 0
    forced = json.loads(capsys.readouterr().out)
    assert forced["n_computed_chunks"] == 1 and forced["n_reused_chunks"] == 0
    rec = _record(out)
    assert rec["fingerprint"] != fp and rec["config"]["config"]["seed"] == 1
    assert sorted(rec["parts"]) == ["chunk-proposed-000000000-000000002", "outputs"]
    # the same config with --force: computed again, not resumed
    assert main(argv + ["--seed", "1", "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["n_computed_chunks"] == 1


def test_sweep_resume_needs_a_run_and_agrees_with_force(tmp_path, capsys):
    assert "nothing to resume" in _error(capsys, SWEEP + ["--out", str(tmp_path / "none"), "--resume"])
    assert not (tmp_path / "none").exists()
    assert "--force and --resume" in _error(capsys, SWEEP + ["--out", str(tmp_path / "x"), "--force", "--resume"])
    assert "--no-resume" in _error(capsys, SWEEP + ["--out", str(tmp_path / "x"), "--resume", "--no-resume"])
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    assert "no run.json" in _error(capsys, SWEEP + ["--out", str(tmp_path / "foreign")])


def test_tune_refuses_another_config_force_starts_afresh(tmp_path, capsys):
    out = tmp_path / "t"
    argv = TUNE + ["--out", str(out), "--stop-after", "0"]  # a checkpoint of the start point, no step compiled
    assert main(argv) == 0
    rec = _record(out)
    assert rec["command"] == "tune" and rec["parts"]["checkpoint"]["files"] == ["checkpoint.npz"]
    line = _error(capsys, argv + ["--seed", "3"])
    assert repr(str(out)) in line and "seed: 0 -> 3" in line and "--force" in line
    assert _error(capsys, TUNE + ["--out", str(out), "--seed", "3", "--resume"]) == line
    assert main(argv + ["--seed", "3", "--force"]) == 0
    assert _record(out)["fingerprint"] != rec["fingerprint"] and (out / "checkpoint.npz").is_file()
    assert main(TUNE + ["--out", str(out), "--seed", "3", "--resume", "--stop-after", "0"]) == 0


def test_tune_resume_needs_a_checkpoint_of_this_config(tmp_path, capsys):
    out = tmp_path / "t"
    assert "nothing to resume" in _error(capsys, TUNE + ["--out", str(out), "--resume"])
    assert main(TUNE + ["--out", str(out), "--stop-after", "0"]) == 0
    (out / "checkpoint.npz").unlink()  # a run killed before its first checkpoint
    line = _error(capsys, TUNE + ["--out", str(out), "--resume"])
    assert "nothing to resume" in line and "checkpoint.npz" in line
    assert "--force and --resume" in _error(capsys, TUNE + ["--out", str(out), "--force", "--resume"])
