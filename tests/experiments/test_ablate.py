"""The batched-run ablation (experiments/bench/ablate.py): runs end to end, and the previous
formulations (RBF small reductions, plant state as three arrays, XLA's float64 log) give the same
results as the current ones."""

from __future__ import annotations

import json

from experiments.bench import ablate


def test_ablation_tiny_and_rbf_formulations_agree(tmp_path):
    variants = ("base", *ablate.SAME_MODEL, "no_friction")
    res = ablate.run(n=8, steps=200, repeats=1, swept_nu=True, variants=variants)
    rows = {r["variant"]: r for r in res["rows"]}
    assert set(rows) == set(variants)
    assert rows["base"]["share_of_base"] == 1.0
    for v in ablate.SAME_MODEL:
        assert rows[v]["max_rel_diff_sum_e2_vs_base"] <= 1e-12, v
    # the swept nu takes the general power, so the log variant is a different computation
    assert rows["library_log"]["max_rel_diff_sum_e2_vs_base"] > 0.0
    # removing the friction changes the loop (once the tool moves): the check would see a wrong formulation
    assert rows["no_friction"]["max_rel_diff_sum_e2_vs_base"] > 1e-6
    md = ablate.markdown(res)
    assert "previous RBF formulation" in md and md.count("\n| ") == len(variants) + 1
    assert all(r["cores_used"] > 0 for r in res["rows"])


def test_ablation_cli_writes_json(tmp_path):
    assert ablate.main(["--n", "4", "--steps", "10", "--repeats", "1", "--variants", "base", "substeps_5",
                        "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "ablate.json").read_text())
    assert [r["variant"] for r in res["rows"]] == ["base", "substeps_5"]
    assert (tmp_path / "ablate.md").exists()


def test_ablation_grouped_structure(tmp_path):
    # --map-batch: lax.map over vmapped groups (the sweep runner's CPU structure), its own output files
    assert ablate.main(["--n", "8", "--steps", "10", "--repeats", "1", "--variants", "base", "contact_recomputed",
                        "--map-batch", "4", "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "ablate_groups_4.json").read_text())
    assert res["map_batch"] == 4 and [r["variant"] for r in res["rows"]] == ["base", "contact_recomputed"]
    assert res["rows"][1]["max_rel_diff_sum_e2_vs_base"] <= 1e-12
    assert "groups of 4" in (tmp_path / "ablate_groups_4.md").read_text()


def test_ablation_group_size_ab_with_every_metric(tmp_path):
    # several --map-batch sizes: every variant with each, in one process; --all-metrics returns what a sweep point does
    import jax

    try:  # --dtype float32 turns x64 off for the process; the rest of the suite runs in float64
        assert ablate.main(["--n", "8", "--steps", "10", "--repeats", "1", "--variants", "base", "--map-batch", "0",
                            "4", "--all-metrics", "--dtype", "float32", "--out", str(tmp_path)]) == 0
    finally:
        jax.config.update("jax_enable_x64", True)
    res = json.loads((tmp_path / "ablate_groups_0_4_all_metrics_float32.json").read_text())
    assert res["map_batch"] == [0, 4] and res["all_metrics"] and res["dtype"] == "float32"
    assert [r["variant"] for r in res["rows"]] == ["base@0", "base@4"]
    assert res["rows"][1]["max_rel_diff_sum_e2_vs_base"] <= 1e-6  # float32: grouped and vmapped agree to rounding
    md = (tmp_path / "ablate_groups_0_4_all_metrics_float32.md").read_text()
    assert "group sizes 0 / 4" in md and ", one vmap |" in md and ", groups of 4 |" in md
