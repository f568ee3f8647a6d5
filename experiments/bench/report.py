"""Run the benchmark groups, check the targets, write JSON and a Markdown table."""

from __future__ import annotations

import math
import os
import platform
from pathlib import Path

from jaxforce._xla.flags import cpu_has_avx512, xla_flags
from .measure import DGEMM_N, run_group

# Targets of issues 2 and 6 (see docs/performance.md).
TARGETS = {
    "single_ms": 15.0,  # one 5 s run, float64, CPU, after compilation
    "single_ratio": 1.5,  # jaxforce / numba reference, one run
    "batch_ratio": 3.0,  # jaxforce / reference prange throughput (float64, all cores)
    "floor_ratio": 2.0,  # batched time / flop-count floor
    "grad_ratio": 5.0,  # gradient / forward
    "compile_forward_s": 2.0,
    "compile_grad_s": 5.0,
}


def _plan(cfg: dict) -> list[tuple[str, str, dict, dict]]:
    """``(key, group, config, flags)`` for every worker to run."""
    skip = set(cfg["skip"])
    base = {k: cfg[k] for k in ("repeats", "duration", "batch_duration", "sizes", "max_seconds")}
    plan = [
        ("check", "check", base, {}),
        ("single", "single", {**base, "ablations": not cfg["quick"], "return_F": True}, {}),
    ]
    if "default_flags" not in skip:
        plan.append(("single_default_flags", "single", {**base, "reference": False}, {"fast": False}))
    if "batch" not in skip:
        n_dev = cfg["devices"] if "sharded" not in skip else 1
        variants = [v for v in ("vmap", "vmap_sharded", "chunked", "chunked_sharded")
                    if not ("sharded" in skip and v.endswith("_sharded")) and not ("chunked" in skip and "chunked" in v)]
        batch = {**base, "chunk": cfg["chunk"], "variants": variants}
        # the floor's dense peak, interleaved with the largest batch (only where the floor is computed)
        plan.append(("batch", "batch", {**batch, "dgemm": "flops" not in skip}, {"n_devices": n_dev}))
        if "vector_width" not in skip and cpu_has_avx512():  # the largest N again with XLA's own vector width
            plan.append(("batch_default_width", "batch", {**batch, "reference": False, "sizes": cfg["sizes"][-1:]},
                         {"n_devices": n_dev, "vector_width": 0}))
    if "grad" not in skip:
        plan.append(("grad", "grad", base, {}))
    if "float32" not in skip:
        plan.append(("single_float32", "single", {**base, "dtype": "float32", "reference": False, "return_F": True}, {}))
        if "batch" not in skip:
            plan.append(("batch_float32", "batch", {**base, "dtype": "float32", "reference": False,
                                                    "sizes": cfg["sizes"][-1:], "chunk": cfg["chunk"]},
                         {"n_devices": cfg["devices"]}))
    if "flops" not in skip:
        plan.append(("flops", "flops", base, {}))
    return plan


def run_benchmark(cfg: dict, out_dir: str, name: str = "bench") -> int:
    """Run every group, print the table, write ``<out>/<name>.json`` and ``.md``; 0 if the check passed."""
    from tqdm import tqdm

    from jaxforce.io import atomic_write_text, ensure_writable_dir, manifest, write_json

    out = ensure_writable_dir(out_dir)
    results: dict = {}
    plan = _plan(cfg)
    bar = tqdm(plan, desc="bench", unit="group")
    for key, group, gcfg, flags in bar:
        bar.set_postfix_str(key)
        results[key] = run_group(group, gcfg, **flags)
        if key == "check" and not results[key].get("ok"):
            bar.close()
            break
    summary = summarise(results, cfg)
    doc = manifest(cfg, seed=1, machine=_machine(), fast_xla_flags=xla_flags(base=""), results=results, summary=summary)
    _strip_trajectories(doc["results"])
    write_json(out / f"{name}.json", doc)
    md = markdown(results, summary, cfg)
    atomic_write_text(Path(out) / f"{name}.md", md)
    print(md)
    print(f"wrote {out / (name + '.json')} and {out / (name + '.md')}")
    return 0 if summary["check_ok"] else 1


def _machine() -> dict:
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), "")
    except OSError:  # pragma: no cover
        pass
    return {"cpu": model, "cores": os.cpu_count(), "platform": platform.platform()}


def _strip_trajectories(results: dict) -> None:
    for r in results.values():
        if isinstance(r, dict):
            r.pop("F", None)


def _get(d: dict, *path, default=math.nan):
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return default
        d = d[p]
    return d


def summarise(results: dict, cfg: dict) -> dict:
    """Headline numbers and the targets met or not."""
    import numpy as np

    check = results.get("check", {})
    s: dict = {"check_ok": bool(check.get("ok")), "check_error": check.get("error")}
    if not s["check_ok"]:
        s["refused"] = "jaxforce and the reference disagree (or the check failed): no speed numbers are reported"
        return s
    single = results.get("single", {})
    s["single_ms"] = _get(single, "jaxforce_record", "median_ms")
    s["single_ref_ms"] = _get(single, "reference", "median_ms")
    s["single_ratio"] = _get(single, "ratio_median")
    s["compile_forward_s"] = _get(single, "jaxforce_record", "compile_s")
    s["single_default_flags_ms"] = _get(results, "single_default_flags", "jaxforce_record", "median_ms")
    s["compile_default_flags_s"] = _get(results, "single_default_flags", "jaxforce_record", "compile_s")
    cases = _get(results, "batch", "cases", default=[])
    if cases and "throughput_ratio" in cases[-1]:
        big = cases[-1]
        best = big[big["best"]]["run_steps_per_s"]
        s["batch_N"] = big["N"]
        s["batch_best_variant"] = big["best"]
        s["batch_run_steps_per_s"] = best
        s["batch_ref_run_steps_per_s"] = _get(big, "reference", "run_steps_per_s")
        s["batch_ratio"] = big["throughput_ratio"]
        dw = _get(results, "batch_default_width", "cases", default=[])
        if dw and dw[-1]["N"] == big["N"] and "best" in dw[-1]:
            s["batch_default_width_run_steps_per_s"] = dw[-1][dw[-1]["best"]]["run_steps_per_s"]
            s["vector_width_ratio"] = best / s["batch_default_width_run_steps_per_s"]
        fl = results.get("flops", {})
        if "flop_equivalents_per_step" in fl:
            # The dense peak: the higher (stricter floor) of the one measured interleaved with the
            # batched calls (same worker, same minutes) and the flops group's separate burst, so that a
            # slow spell of the machine during either measurement cannot make the floor easier to meet.
            inter = _get(big, "dgemm", "peak_flops")
            peak = max(inter or 0.0, fl["dgemm_peak_flops"])
            s["floor_dgemm_source"] = ("interleaved with the batched runs" if inter and inter >= fl["dgemm_peak_flops"]
                                       else "separate flops worker")
            s["floor_dgemm_interleaved_flops"] = inter
            s["floor_dgemm_peak_flops"] = peak
            floor_rate = peak / fl["flop_equivalents_per_step"]  # run-steps/s at peak
            s["floor_run_steps_per_s"] = floor_rate
            s["floor_ratio"] = floor_rate / best
    grad = results.get("grad", {})
    if "forward" in grad:
        # the target is for reverse mode; the faster of plain and checkpointed counts
        rev = min(("grad_reverse", "grad_reverse_checkpoint"), key=lambda k: grad[k]["ratio_to_forward"])
        s["grad_variant"] = rev
        s["grad_ratio"] = grad[rev]["ratio_to_forward"]
        s["compile_grad_s"] = grad[rev]["compile_s"]
        s["grad_ratio_jacfwd"] = grad["grad_forward_jacfwd"]["ratio_to_forward"]
    f32 = results.get("single_float32", {})
    if "F" in f32 and "F" in single:
        F64, F32 = np.asarray(single["F"]), np.asarray(f32["F"])
        s["float32_max_rel_diff"] = float(np.max(np.abs(F32 - F64)) / max(np.max(np.abs(F64)), 1e-300))
        s["float32_single_ms"] = _get(f32, "jaxforce_record", "median_ms")
    met = {}
    for key, limit in TARGETS.items():
        v = s.get(key, math.nan)
        if key == "batch_ratio":
            met[key] = bool(v >= limit)
        else:
            met[key] = bool(v <= limit)
    if cfg.get("quick"):
        met = {k: None for k in met}  # tiny sizes: targets do not apply
    s["targets"] = TARGETS
    s["targets_met"] = met
    return s


def _gflops(v):
    return None if v is None else v / 1e9


def _f(v, fmt="{:.3g}") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return fmt.format(v)


def markdown(results: dict, s: dict, cfg: dict) -> str:
    """The results as Markdown tables."""
    m = _machine()
    lines = [
        "# jaxforce bench",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores. Times are medians over {cfg['repeats']} calls after "
        "compilation (min/max in the JSON); jaxforce and the numba reference are timed interleaved.",
        "",
    ]
    check = results.get("check", {})
    if not s["check_ok"]:
        lines += ["**REFUSED**: " + s.get("refused", ""), "", "```", str(check)[:3000], "```"]
        return "\n".join(lines) + "\n"
    lines += [
        "## Agreement with the reference (force trajectory, float64)",
        "",
        "| case | max relative difference | ok (<= 1e-9) |",
        "|---|---|---|",
    ]
    for case in ("noise_off", "same_noise"):
        lines.append(f"| {case} | {check[case]['max_rel_diff']:.2e} | {check[case]['ok']} |")
    single = results.get("single", {})
    n = single.get("n_steps", 0)
    lines += ["", f"## One simulation ({n} control steps x {single.get('substeps', '?')} RK4 substeps)", "",
              "| variant | median ms | min ms | compile s |", "|---|---|---|---|"]
    rows = [(k, v) for k, v in single.items() if k.startswith("jaxforce_") or k == "reference"]
    dflt = results.get("single_default_flags", {})
    rows += [(f"{k} (default XLA flags)", v) for k, v in dflt.items() if k.startswith("jaxforce_")]
    f32 = results.get("single_float32", {})
    rows += [(f"{k} (float32)", v) for k, v in f32.items() if k.startswith("jaxforce_")]
    for k, v in rows:
        lines.append(f"| {k} | {_f(v.get('median_ms'))} | {_f(v.get('min_ms'))} | {_f(v.get('compile_s'))} |")
    lines += ["", f"jaxforce / reference (median): **{_f(s.get('single_ratio'))}**"]
    cases = _get(results, "batch", "cases", default=[])
    if cases:
        b = results["batch"]
        names = b["variants"]
        f32b = {c["N"]: c for c in _get(results, "batch_float32", "cases", default=[])}
        labels = {"vmap": "vmap, 1 device", "vmap_sharded": f"vmap, shard_map over {b['devices']} devices",
                  "chunked": f"lax.map chunks of {b['chunk']}, 1 device",
                  "chunked_sharded": f"lax.map chunks of {b['chunk']}, shard_map over {b['devices']} devices"}
        lines += ["", f"## Batched throughput (run-steps/s; each run {b['n_steps']} steps, float64)", "",
                  "| N | " + " | ".join(f"jaxforce {labels[k]}" for k in names)
                  + " | reference prange | ratio best/ref | cores used (best / ref) | peak RSS MiB (vmap / best) "
                  "| compile s (best) | float32, best variant |",
                  "|" + "---|" * (len(names) + 7)]
        for c in cases:
            r = _get(c, "reference", "run_steps_per_s")
            best = c.get("best", names[0])
            f32 = f32b.get(c["N"], {})
            f32v = max((_get(f32, k, "run_steps_per_s") for k in names if k in f32), default=math.nan)
            lines.append(
                f"| {c['N']} | " + " | ".join(_f(_get(c, k, "run_steps_per_s")) for k in names)
                + f" | {_f(r)} | {_f(c.get('throughput_ratio'))} ({best}) "
                f"| {_f(_get(c, best, 'cores_used'), '{:.2f}')} / {_f(_get(c, 'reference', 'cores_used'), '{:.2f}')} "
                f"| {_f(_get(c, names[0], 'peak_rss_mb'), '{:.0f}')} / {_f(_get(c, best, 'peak_rss_mb'), '{:.0f}')} "
                f"| {_f(_get(c, best, 'compile_s'))} | {_f(f32v)} |"
            )
        lines += ["", "Reference: the same loop compiled by numba, runs spread over all cores with `prange`. "
                  "Cores used = process CPU time / wall time during the timed calls (less than the core count "
                  "when other processes load the machine)."]
        if "vector_width_ratio" in s:
            lines += ["", f"With XLA's default vector width (no `--xla_cpu_prefer_vector_width=512`; a separate worker "
                      f"after the batch group, not interleaved) the best variant at N = {s['batch_N']} ran "
                      f"{_f(s['batch_default_width_run_steps_per_s'])} run-steps/s: the wide-vector preference gave "
                      f"**{_f(s['vector_width_ratio'], '{:.2f}')}x** in this run."]
    grad = results.get("grad", {})
    if "forward" in grad:
        lines += ["", f"## Gradient of the tracking loss in ({', '.join(grad['gains'])}), {grad['n_steps']} steps",
                  "", "| computation | median ms | ratio to forward | compile s | peak RSS MiB |",
                  "|---|---|---|---|---|"]
        for k in ("forward", "grad_reverse", "grad_reverse_checkpoint", "grad_forward_jacfwd"):
            v = grad[k]
            lines.append(f"| {k} | {_f(v['median_ms'])} | {_f(v.get('ratio_to_forward'))} | {_f(v['compile_s'])} "
                         f"| {_f(v['peak_rss_mb'], '{:.0f}')} |")
        agree = grad.get("grad_agreement_rel", {})
        lines.append("")
        lines.append("Gradient agreement with plain reverse mode (max rel): "
                     + ", ".join(f"{k} {v:.1e}" for k, v in agree.items()))
    fl = results.get("flops", {})
    if "flops_per_step" in fl:
        lines += ["", "## Flop-count floor", "",
                  f"XLA cost analysis of one control step: {fl['flops_per_step']:.0f} flops + "
                  f"{fl['transcendentals_per_step']:.0f} transcendentals (weighted x{fl['transcendental_weight']:.0f}) "
                  f"= {fl['flop_equivalents_per_step']:.0f} flop-equivalents (the controller counted with its "
                  f"state update). Measured float64 dgemm peak (best of the {DGEMM_N}^3 matmuls, all cores): "
                  f"{_f(_gflops(s.get('floor_dgemm_interleaved_flops')), '{:.1f}')} GFLOP/s interleaved with the "
                  f"batched runs, {fl['dgemm_peak_flops'] / 1e9:.1f} GFLOP/s in the separate flops worker; the "
                  f"higher sets the floor.",
                  f"Floor: {_f(s.get('floor_run_steps_per_s'))} run-steps/s; best batched jaxforce is "
                  f"**{_f(s.get('floor_ratio'))}x** slower than the floor."]
    if "float32_max_rel_diff" in s:
        lines += ["", f"float32 vs float64 force trajectory: max relative difference {s['float32_max_rel_diff']:.1e}."]
    lines += ["", "## Targets", "", "| target | limit | measured | met |", "|---|---|---|---|"]
    for k, lim in s.get("targets", {}).items():
        lines.append(f"| {k} | {'>=' if k == 'batch_ratio' else '<='} {lim} | {_f(s.get(k))} | {s['targets_met'].get(k)} |")
    errors = {k: v["error"] for k, v in results.items() if isinstance(v, dict) and "error" in v}
    if errors:
        lines += ["", "## Errors", ""] + [f"* {k}: `{v.splitlines()[-1] if v else ''}`" for k, v in errors.items()]
    return "\n".join(lines) + "\n"
