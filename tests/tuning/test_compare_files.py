"""tuning.compare's files: --out and --merge checked before anything runs, a study's folder kept, the
report's plot and machine line. The simulator never runs: ``run_problem`` is replaced by a fake."""

import json

import pytest

import tuning.compare as cmp

BASE = ["--problems", "paper,robust", "--methods", "pathwise,cmaes", "--seeds", "2", "--budget", "108", "--quiet"]


def fake_problem(name: str, seeds: int = 2, budget: int = 108, methods=("pathwise", "cmaes")) -> dict:
    """A problem's entry of compare.json with every key that markdown and plot read."""
    curve = [[5.0 - k / 4 + j / 10 for j in range(seeds)] for k in range(3)]
    q = {"median": 4.5, "q25": 4.4, "q75": 4.6, "per_seed": curve[-1]}
    ms = {}
    for m in methods:
        ms[m] = {"sims": [0, budget // 2, budget], "train": curve, "heldout": curve, "final": {"train": q, "heldout": q},
                 "sims_per_step": 12, "steps": budget // 12, "wall_s": 0.1}
        if m != "cmaes":
            ms[m].update(step_cost_x_forward_batch=2.0, cost_per_sim_forward_equiv=1.0)
    return {"config": {"objective": {"transform": "log" if name.startswith("robust") else "none"}},
            "config_path": cmp.PROBLEMS[name], "budget": budget, "n_scalars": 6, "n_train": 6, "n_heldout": 12,
            "start": {"train": 5.0, "heldout": 7.0}, "methods": ms, "gradient_objective": None,
            "cost": {"grad_ratio": 2.5, "grad_mode": "forward", "batch": f"{seeds} x 6"}}


@pytest.fixture
def runs(monkeypatch):
    """Replaces run_problem; the list of problems it was asked to run."""
    calls = []

    def run_problem(name, path, seeds, budget, methods, progress=True, train_objective=None, optimizer=None):
        calls.append(name)
        return fake_problem(name, len(seeds), budget or 1080, methods)

    monkeypatch.setattr(cmp, "run_problem", run_problem)
    return calls


def refused(capsys, argv, *words) -> str:
    """``main(argv)`` exits 2 with one stderr line holding every one of ``words``."""
    rc = cmp.main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and all(w in err for w in words), err
    return err


@pytest.mark.parametrize("where", ["file", "/proc/x"])
def test_an_out_that_is_a_file_or_cannot_be_made_is_refused_before_running(where, tmp_path, capsys, runs):
    out = tmp_path / "f" if where == "file" else where
    if where == "file":
        out.write_text("keep me")
    refused(capsys, [*BASE, "--out", out], "--out", str(out))
    assert runs == []
    assert where != "file" or out.read_text() == "keep me"


@pytest.mark.parametrize("change, field", [
    (["--seeds", "3"], "seeds [0, 1] there, [0, 1, 2] here"),
    (["--budget", "216"], "budget 108 there, 216 here"),
    (["--methods", "cmaes"], "methods ['cmaes', 'pathwise'] there, ['cmaes'] here"),
    (["--problems", "paper"], "problems ['paper', 'robust'] there, ['paper'] here"),
    (["--optimizer", "guard_scale=2"], "optimizer [] there, ['guard_scale=2'] here"),
    (["--train-objective", "p=4"], "train_objective [] there, ['p=4'] here"),
])
def test_an_out_of_another_study_is_refused_unless_forced(change, field, tmp_path, capsys, runs):
    out = tmp_path / "c"
    assert cmp.main([*BASE, "--out", str(out)]) == 0
    before = (out / "compare.json").read_bytes()
    runs.clear()
    refused(capsys, [*BASE, *change, "--out", out], f"--out = {str(out)!r} holds another study", field, "--force")
    assert runs == [] and (out / "compare.json").read_bytes() == before
    assert cmp.main([*BASE, *change, "--out", str(out), "--force"]) == 0 and runs


def test_a_rerun_of_the_same_study_keeps_its_complete_problems(tmp_path, capsys, runs, monkeypatch):
    out = tmp_path / "c"
    fake = cmp.run_problem

    def interrupted(name, *a, **k):  # Ctrl-C while the second problem runs
        if name == "robust":
            raise KeyboardInterrupt
        return fake(name, *a, **k)

    monkeypatch.setattr(cmp, "run_problem", interrupted)
    assert cmp.main([*BASE, "--out", str(out)]) == 130
    first = json.loads((out / "compare.json").read_text())
    assert list(first["problems"]) == ["paper"] and first["meta"]["not_run"] == ["robust"]
    targets = first["problems"]["paper"].pop("targets")  # as in a file older than the targets' fields
    assert "ci_train" in targets["pathwise"]
    (out / "compare.json").write_text(json.dumps(first))
    monkeypatch.setattr(cmp, "run_problem", fake)
    runs.clear()
    assert cmp.main([*BASE, "--out", str(out)]) == 0
    assert runs == ["robust"] and "[paper] complete" in capsys.readouterr().out
    res = json.loads((out / "compare.json").read_text())
    assert res["problems"]["paper"].pop("targets") == targets  # made again for the kept problem
    assert res["problems"]["paper"] == first["problems"]["paper"] and res["meta"]["kept"] == ["paper"]
    assert res["earlier"]["meta"]["command"] == first["meta"]["command"]
    assert "Kept from an earlier run of this study" in (out / "compare.md").read_text()
    runs.clear()
    assert cmp.main([*BASE, "--out", str(out), "--force"]) == 0 and runs == ["paper", "robust"]


def part(tmp_path, name, *args) -> str:
    """A compare.json of problem ``name`` (BASE's flags, ``args`` replacing some), written by the tool."""
    out = tmp_path / name
    flags = dict(zip(BASE[:-1:2], BASE[1:-1:2]))
    flags.update({"--problems": name.split("-")[0], **dict(zip(args[::2], args[1::2]))})
    assert cmp.main([*(x for kv in flags.items() for x in kv), "--quiet", "--out", str(out)]) == 0
    return str(out / "compare.json")


@pytest.mark.parametrize("change, field", [
    (["--seeds", "3"], "seeds [0, 1] in"),
    (["--budget", "216"], "budget 108 in"),
    (["--methods", "cmaes"], "methods ['cmaes', 'pathwise'] in"),
])
def test_merge_refuses_parts_of_different_studies(change, field, tmp_path, capsys, runs):
    a, b = part(tmp_path, "paper"), part(tmp_path, "robust", *change)
    refused(capsys, ["--merge", a, b, "--out", tmp_path / "m"], "--merge:", field, repr(a), repr(b))
    assert not (tmp_path / "m").exists()


def test_merge_refuses_overlapping_problems_and_records_the_merged_study(tmp_path, capsys, runs):
    a, b, c = part(tmp_path, "paper"), part(tmp_path, "paper-again"), part(tmp_path, "robust")
    refused(capsys, ["--merge", a, b, "--out", tmp_path / "m"], "problem 'paper'", repr(a), repr(b))
    assert cmp.main(["--merge", a, c, "--out", str(tmp_path / "m")]) == 0
    merged = json.loads((tmp_path / "m" / "compare.json").read_text())["problems"]
    assert "ci_train" in merged["paper"]["targets"]["pathwise"]  # the targets are made again, interval and all
    runs.clear()  # the merged file is the study of both problems: rerunning it keeps them
    assert cmp.main([*BASE, "--out", str(tmp_path / "m")]) == 0 and runs == []


@pytest.mark.parametrize("content, words", [
    (None, ["cannot be read"]),
    ("not json {", ["is not JSON"]),
    ("[1, 2]", ["has no JSON object"]),
    ('{"problems": {}}', ["has no 'meta'"]),
])
def test_merge_names_a_file_it_cannot_use(content, words, tmp_path, capsys, runs):
    good, bad = part(tmp_path, "paper"), tmp_path / "bad.json"
    if content is not None:
        bad.write_text(content)
    refused(capsys, ["--merge", good, bad, "--out", tmp_path / "m"], "--merge", str(bad), *words)


@pytest.mark.parametrize("flag", [["--problems", "paper"], ["--methods", "cmaes"], ["--seeds", "2"],
                                  ["--first-seed", "3"], ["--budget", "108"], ["--optimizer", "lr=0.1"],
                                  ["--train-objective", "p=4"]])
def test_merge_refuses_the_study_flags_it_would_ignore(flag, tmp_path, capsys, runs):
    a, b = part(tmp_path, "paper"), part(tmp_path, "robust")
    refused(capsys, ["--merge", a, b, *flag, "--out", tmp_path / "m"], f"{flag[0]} = ", "with --merge")
    assert not (tmp_path / "m").exists()


def test_first_seed_runs_other_seeds_as_another_study(tmp_path, capsys, monkeypatch):
    got = []

    def run_problem(name, path, seeds, budget, methods, progress=True, train_objective=None, optimizer=None):
        got.append(list(seeds))
        return fake_problem(name, len(seeds), budget or 1080, methods)

    monkeypatch.setattr(cmp, "run_problem", run_problem)
    out = tmp_path / "c"
    assert cmp.main([*BASE, "--first-seed", "10", "--out", str(out)]) == 0
    assert got == [[10, 11], [10, 11]]
    assert json.loads((out / "compare.json").read_text())["meta"]["seeds"] == [10, 11]
    refused(capsys, [*BASE, "--out", out], "holds another study", "seeds")  # seeds 0, 1: not the same study
    for bad in ("-1", str(cmp.MAX_SEED)):
        refused(capsys, [*BASE, "--first-seed", bad, "--out", tmp_path / "d"], f"--first-seed = {bad}",
                f"[0, {cmp.MAX_SEED - 2}]")
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("flag, value, twice", [("--methods", "pathwise,pathwise,cmaes", "pathwise"),
                                                ("--problems", "paper,robust,paper", "paper")])
def test_a_name_given_twice_is_refused(flag, value, twice, tmp_path, capsys, runs):
    refused(capsys, [*BASE, flag, value, "--out", tmp_path / "c"], f"{flag} = {value!r}", f"names {twice} more than once")
    assert runs == [] and not (tmp_path / "c").exists()


def study(problems=("paper",), cpu_count=16, platform="Linux-test-x86_64") -> dict:
    return {"problems": {p: fake_problem(p) for p in problems},
            "meta": {"command": "python -m tuning.compare", "seeds": [0, 1], "wall_s": 60.0, "cpu_s": 60.0,
                     "load_start": 0.5, "load_end": 0.7, "cpu_count": cpu_count, "not_run": []},
            "manifest": {"config": {"problems": {p: cmp.PROBLEMS[p] for p in problems}},
                         "versions": {"platform": platform}}}


def test_the_report_names_the_machine_it_ran_on():
    line = cmp.markdown(study()).splitlines()[2]
    assert "on 16 CPUs (Linux-test-x86_64)" in line and "2-core" not in line
    parts = [study(["paper"]), study(["robust"], 4, "Darwin-arm64")]
    line = cmp.markdown(cmp.merged(["a", "b"], parts)).splitlines()[2]
    assert "on 16 CPUs (Linux-test-x86_64) and 4 CPUs (Darwin-arm64)" in line


def test_the_plot_of_one_problem_keeps_its_y_labels_apart_and_inside(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    boxes = {}
    save = Figure.savefig

    def savefig(fig, *a, **k):
        save(fig, *a, **k)
        r = fig.canvas.get_renderer()
        boxes["fig"] = fig.bbox
        boxes["labels"] = [ax.yaxis.label.get_window_extent(r) for ax in fig.axes]

    monkeypatch.setattr(Figure, "savefig", savefig)
    cmp.plot(study(), tmp_path / "compare.png")
    top, bottom = boxes["labels"]
    f = boxes["fig"]
    assert all(f.x0 <= b.x0 and b.x1 <= f.x1 and f.y0 <= b.y0 and b.y1 <= f.y1 for b in (top, bottom))
    assert not top.overlaps(bottom), (top, bottom)
