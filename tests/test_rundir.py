"""jaxforce.rundir: a run records only files inside its own folder, and --force deletes every file an
earlier run of the folder recorded (its parts', resumed or restarted), never a file outside it."""

from __future__ import annotations

import json
import shutil

import pytest

from jaxforce import rundir

A, B = {"x": 1}, {"x": 2}


def _write(path, *names):
    for n in names:
        (path / n).write_text(n)


def test_absolute_paths_are_recorded_relative_and_outside_ones_refused(tmp_path):
    out = tmp_path / "run"
    rd = rundir.prepare(out, A, command="t")
    _write(out, "m.json")
    rd = rd.mark_part("results", "f", [out / "m.json", "m.json"])
    assert rd.part("results")["files"] == ["m.json"]
    (tmp_path / "elsewhere.json").write_text("{}")
    with pytest.raises(ValueError, match="not inside the run folder"):
        rd.mark_part("results", "f", [tmp_path / "elsewhere.json"])


def test_force_on_a_copied_folder_leaves_the_original_alone(tmp_path):
    """A record of an older version named absolute paths: forcing a copy of its folder must not delete
    the original's files through them."""
    src = tmp_path / "src"
    rundir.prepare(src, A, command="t")
    _write(src, "m.json", "t.npz")
    rec = json.loads((src / rundir.RUN_FILE).read_text())
    rec["parts"] = {"results": {"fingerprint": "f", "files": [str(src / "m.json"), str(src / "t.npz")]}}
    (src / rundir.RUN_FILE).write_text(json.dumps(rec))
    dst = tmp_path / "dst"
    shutil.copytree(src, dst)
    rundir.prepare(dst, B, command="t", force=True)
    assert (src / "m.json").exists() and (src / "t.npz").exists()


def test_force_deletes_files_of_restarted_and_resumed_runs(tmp_path):
    out = tmp_path / "run"
    rd = rundir.prepare(out, A, command="t")
    _write(out, "a.png", "m.json")
    rd.mark_part("plots", "p1", ["a.png"]).mark_part("results", "r", ["m.json"])
    # the same config again, figures in another format: the first run's figures stay, still recorded
    rd = rundir.prepare(out, A, command="t")
    assert sorted(json.loads((out / rundir.RUN_FILE).read_text())["earlier_files"]) == ["a.png", "m.json"]
    _write(out, "a.svg")
    rd = rd.mark_part("plots", "p2", ["a.svg"])
    # resumed, a third format: the part's list keeps the svg
    rd = rundir.prepare(out, A, command="t", resume=True)
    _write(out, "a.pdf")
    rd = rd.mark_part("plots", "p3", ["a.pdf"])
    assert rd.part("plots")["files"] == ["a.pdf", "a.svg"]
    _write(out, "notes.txt")  # not a run's file
    rundir.prepare(out, B, command="t", force=True)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", rundir.RUN_FILE]


def test_every_start_and_resume_is_recorded(tmp_path):
    """A resumed run's results may come from several command lines, versions and commits: run.json lists them."""
    out = tmp_path / "run"
    rundir.prepare(out, A, command="t")
    rundir.prepare(out, A, command="t", resume=True)
    inv = json.loads((out / rundir.RUN_FILE).read_text())["invocations"]
    assert len(inv) == 2 and all({"argv", "time", "jaxforce_version", "git"} <= set(i) for i in inv)
    rundir.prepare(out, B, command="t", force=True)  # a new run: its own list
    assert len(json.loads((out / rundir.RUN_FILE).read_text())["invocations"]) == 1
