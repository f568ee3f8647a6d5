"""The batched-run ablation (experiments/bench/ablate.py): explicit options only, each variant a program of
its own, the same-model variants giving the base's sums."""

from __future__ import annotations

import json

from experiments.bench import ablate


def test_variants_are_distinct_programs_and_same_model_ones_agree(tmp_path):
    variants = ("base", "hints_off", "one_vmap", "nu_swept", "substeps_5", "float32")
    res = ablate.run(n=8, steps=300, repeats=1, base=ablate.Options(group=4), variants=variants)  # 0.3 s: in contact
    rows = {r["variant"]: r for r in res["rows"]}
    assert set(rows) == set(variants) and rows["base"]["share_of_base"] == 1.0
    # a variant that silently ran another variant's program would share its fingerprint
    programs = [r["program"] for r in res["rows"]]
    assert len(set(programs)) == len(programs), programs
    for v in ("hints_off", "one_vmap"):  # same model: the hints and the grouping change layouts, not values
        assert rows[v]["max_rel_diff_sum_e2_vs_base"] <= 1e-12, v
        assert rows[v]["same_process_as_base"]
    for v in ("nu_swept", "substeps_5"):  # other models: their sums must differ, or the option did not arrive
        assert rows[v]["max_rel_diff_sum_e2_vs_base"] > 1e-9, v
    f32 = rows["float32"]
    assert f32["dtype"] == "float32" and not f32["same_process_as_base"]
    # float32 draws its own noise samples (and rounds differently): its sums differ, but stay finite
    assert 0.0 < f32["max_rel_diff_sum_e2_vs_base"] < 1.0
    assert rows["base"]["group"] == 4 and rows["one_vmap"]["group"] == 0
    md = ablate.markdown(res)
    assert md.count("\n| ") == len(variants) + 1 and "float32 (own process)" in md


def test_variant_equal_to_base_is_not_measured_twice():
    jobs = ablate.resolve(("base", "nu_fixed", "nu_swept"), ablate.Options())
    assert list(jobs) == ["base", "nu_swept"]  # nu_fixed on a fixed-nu base is the base itself
    jobs = ablate.resolve(("nu_fixed",), ablate.Options(swept_nu=True))
    assert jobs["nu_fixed"].swept_nu is False


def test_process_wide_settings_get_their_own_worker_flags(tmp_path):
    assert ablate.main(["--n", "4", "--steps", "5", "--repeats", "1", "--group", "2", "--variants", "base",
                        "vector_width_256", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "ablate_groups_2.json").read_text())
    rows = {r["variant"]: r for r in res["rows"]}
    assert "--xla_cpu_prefer_vector_width=256" in rows["vector_width_256"]["xla_flags"]
    assert rows["vector_width_256"]["process"] != rows["base"]["process"]
    assert rows["vector_width_256"]["program"] != rows["base"]["program"]
    assert rows["vector_width_256"]["max_rel_diff_sum_e2_vs_base"] <= 1e-12
    assert (tmp_path / "ablate_groups_2.md").exists()


def test_bad_option_one_line_exit_2(capsys):
    assert ablate.main(["--n", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["python -m experiments.bench.ablate: error: --n = 0 is outside the allowed range: >= 1"]
