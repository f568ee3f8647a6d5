"""Tables (Markdown, CSV, JSON), the paper's claims checked, and ``REPORT.md``.

Every part's numbers go to ``<part>.json`` (means, spreads and every seed's
value) and ``<part>.csv``; :func:`write_report` reads them back, so a report
can be written from parts computed by earlier, interrupted runs.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import jaxforce.io

from . import paper
from .stats import compare, pct_change

FREQ_KEYS = tuple(str(f) for f in paper.FREQS)


def _fmt(x: float, nd: int = 4) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def _ms(s: dict, nd: int = 5) -> str:
    return f"{s['mean']:.{nd}f} ± {s['std']:.{nd}f}"


def _csv_text(header: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in r])
    return buf.getvalue()


# --------------------------------------------------------------------------- per-part tables


def table1_markdown(d: dict) -> str:
    ctrls = d["controllers"]
    head = "| f | error (N) | " + " | ".join(f"{paper.LABELS[n]} sim | {paper.LABELS[n]} paper" for n in ctrls) + " |"
    sep = "|---|---|" + "---|---|" * len(ctrls)
    lines = [head, sep]
    for fk in FREQ_KEYS:
        for m in paper.METRICS:
            cells = []
            for n in ctrls:
                cells += [_ms(d["sim"][n][fk][m]), _fmt(d["paper"][n][fk][m])]
            lines.append(f"| {float(fk):g} Hz | {paper.METRIC_LABELS[m]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table1_csv(d: dict) -> str:
    rows = []
    for n in d["controllers"]:
        for fk in FREQ_KEYS:
            for m in paper.METRICS:
                s = d["sim"][n][fk][m]
                rows.append([n, fk, m, s["mean"], s["std"], s["min"], s["max"], d["paper"][n][fk][m],
                             len(s["values"]), d["sim"][n][fk]["n_diverged"]])
    return _csv_text(["controller", "freq_hz", "metric", "sim_mean", "sim_std", "sim_min", "sim_max", "paper",
                      "n_seeds", "n_diverged"], rows)


def table2_rows(d: dict) -> list[dict]:
    rows = []
    for fk in FREQ_KEYS:
        for m in paper.METRICS:
            s1, s2 = d["single_layer"][fk][m], d["two_layer"][fk][m]
            rows.append({
                "freq": fk, "metric": m, "single": s1, "two": s2,
                "change_pct": pct_change(s2["mean"], s1["mean"]),
                "paper_single": d["paper"]["single_layer"][fk][m], "paper_two": d["paper"]["two_layer"][fk][m],
                "paper_change_pct": d["paper"]["change_pct"][fk][m],
            })
    return rows


def table2_markdown(d: dict) -> str:
    lines = ["| f | error (N) | single-layer sim | two-layer sim | change sim | single paper | two paper | change paper |",
             "|---|---|---|---|---|---|---|---|"]
    for r in table2_rows(d):
        lines.append(f"| {float(r['freq']):g} Hz | {paper.METRIC_LABELS[r['metric']]} | {_ms(r['single'])} | "
                     f"{_ms(r['two'])} | {r['change_pct']:+.1f} % | {_fmt(r['paper_single'])} | "
                     f"{_fmt(r['paper_two'])} | {r['paper_change_pct']:+.2f} % |")
    return "\n".join(lines)


def table2_csv(d: dict) -> str:
    rows = [[r["freq"], r["metric"], r["single"]["mean"], r["single"]["std"], r["two"]["mean"], r["two"]["std"],
             r["change_pct"], r["paper_single"], r["paper_two"], r["paper_change_pct"]] for r in table2_rows(d)]
    return _csv_text(["freq_hz", "metric", "single_mean", "single_std", "two_mean", "two_std", "change_pct",
                      "paper_single", "paper_two", "paper_change_pct"], rows)


def effort_markdown(d: dict) -> str:
    lines = ["| membrane | f | sum abs(u_NN) (V) | sum abs(u_s) (V) | RBFNN share of u_n sim | sum abs(u_NN) paper | share paper |",
             "|---|---|---|---|---|---|---|"]
    for mem, by_f in d["sim"].items():
        for fk in FREQ_KEYS:
            s = by_f[fk]
            p = d["paper"][fk]
            paper_cells = (f"{p['effort_nn']:.2f} | {p['nn_share_pct']:.2f} %" if mem == "single_layer" else "- | -")
            lines.append(f"| {mem.replace('_', '-')} | {float(fk):g} Hz | {_ms(s['effort_nn'], 1)} | "
                         f"{_ms(s['effort_s'], 1)} | {_ms(s['nn_share_pct'], 1)} % | {paper_cells} |")
    return "\n".join(lines)


def effort_csv(d: dict) -> str:
    rows = []
    for mem, by_f in d["sim"].items():
        for fk in FREQ_KEYS:
            s = by_f[fk]
            rows.append([mem, fk, s["effort_nn"]["mean"], s["effort_nn"]["std"], s["effort_s"]["mean"],
                         s["effort_s"]["std"], s["nn_share_pct"]["mean"], s["nn_share_pct"]["std"],
                         d["paper"][fk]["effort_nn"], d["paper"][fk]["nn_share_pct"]])
    return _csv_text(["membrane", "freq_hz", "effort_nn_mean_V", "effort_nn_std_V", "effort_s_mean_V",
                      "effort_s_std_V", "nn_share_pct_mean", "nn_share_pct_std", "paper_effort_nn",
                      "paper_nn_share_pct"], rows)


def robustness_markdown(d: dict) -> str:
    ctrls = d["controllers"]
    lines = []
    for c in d["conditions"]:
        name = c["name"]
        lines.append(f"**{name.replace('_', '-')}** (world `{c['world']}`, membrane `{c['membrane']}`)\n")
        lines.append("| f | error (N) | " + " | ".join(paper.LABELS[n] for n in ctrls) + " | ranking (best first; = tie) |")
        lines.append("|---|---|" + "---|" * len(ctrls) + "---|")
        for fk in FREQ_KEYS:
            for m in ("rmse", "maxae"):
                cells = [_ms(d["sim"][name][n][fk][m]) for n in ctrls]
                lines.append(f"| {float(fk):g} Hz | {paper.METRIC_LABELS[m]} | " + " | ".join(cells) +
                             f" | {d['rankings'][name][fk][m]['text']} |")
        lines.append("")
    return "\n".join(lines)


def robustness_changes_markdown(d: dict) -> str:
    lines = []
    ref = d["reference"]
    for c in d["conditions"]:
        name = c["name"]
        if name == ref:
            continue
        rev = [(fk, m, p) for fk, by_m in d["reversals"][name].items() for m, ps in by_m.items() for p in ps]
        winners = {(fk, m): d["rankings"][name][fk][m]["groups"][0] for fk in FREQ_KEYS for m in ("rmse", "maxae")}
        ref_w = {(fk, m): d["rankings"][ref][fk][m]["groups"][0] for fk in FREQ_KEYS for m in ("rmse", "maxae")}
        changed_w = [k for k in winners if set(winners[k]) != set(ref_w[k])]
        if rev:
            txt = "; ".join(f"{paper.LABELS[a]} better than {paper.LABELS[b]} on single-layer, worse here "
                            f"({paper.METRIC_LABELS[m]}, {float(fk):g} Hz)" for fk, m, (a, b) in rev)
            lines.append(f"- **{name.replace('_', '-')}: the ranking changes** (strict reversals beyond the seed "
                         f"spread): {txt}.")
        else:
            lines.append(f"- **{name.replace('_', '-')}: no strict reversal** of any pair against the single-layer "
                         f"ranking (ties may appear or dissolve).")
        if changed_w:
            lines.append("  Best group differs from single-layer at: " + ", ".join(
                f"{paper.METRIC_LABELS[m]} {float(fk):g} Hz ({' = '.join(paper.LABELS[n] for n in winners[(fk, m)])})"
                for fk, m in changed_w) + ".")
    return "\n".join(lines)


def robustness_csv(d: dict) -> str:
    rows = []
    for c in d["conditions"]:
        for n in d["controllers"]:
            for fk in FREQ_KEYS:
                for m in paper.METRICS:
                    s = d["sim"][c["name"]][n][fk][m]
                    rows.append([c["name"], c["world"], c["membrane"], n, fk, m, s["mean"], s["std"],
                                 d["sim"][c["name"]][n][fk]["n_diverged"]])
    return _csv_text(["condition", "world", "membrane", "controller", "freq_hz", "metric", "mean", "std",
                      "n_diverged"], rows)


def runs_csv(d: dict) -> str:
    """Every seed's value (from ``robustness.json``, which holds every condition)."""
    rows = []
    for c in d["conditions"]:
        for n in d["controllers"]:
            for fk in FREQ_KEYS:
                vals = {m: d["sim"][c["name"]][n][fk][m]["values"] for m in paper.METRICS}
                for i in range(len(vals["rmse"])):
                    rows.append([c["name"], n, fk, i] + [vals[m][i] for m in paper.METRICS])
    return _csv_text(["condition", "controller", "freq_hz", "seed"] + list(paper.METRICS), rows)


MARKDOWN = {"table1": table1_markdown, "table2": table2_markdown, "effort": effort_markdown,
            "robustness": robustness_markdown}
CSV = {"table1": table1_csv, "table2": table2_csv, "effort": effort_csv, "robustness": robustness_csv}


def write_part(out: Path, part: str, data: dict) -> None:
    """``<part>.json`` (every number), ``<part>.csv`` and ``<part>.md`` where the part has a table."""
    out = Path(out)
    if part in CSV:
        jaxforce.io.atomic_write_text(out / f"{part}.csv", CSV[part](data))
        jaxforce.io.atomic_write_text(out / f"{part}.md", MARKDOWN[part](data) + "\n")
    if part == "robustness":
        jaxforce.io.atomic_write_text(out / "runs.csv", runs_csv(data))
    # the JSON last: its presence marks the part as done
    jaxforce.io.write_json(out / f"{part}.json", data)


# --------------------------------------------------------------------------- claims

def _verdict(ok: bool) -> str:
    return "holds" if ok else "does not hold"


def claim1(t1: dict) -> dict:
    ctrls = t1["controllers"]
    others = [n for n in ctrls if n != "proposed"]
    if "proposed" not in ctrls or not others:
        return {"verdict": "not evaluated", "numbers": "needs proposed and at least one baseline"}
    bits, ok = [], True
    for fk in FREQ_KEYS:
        for m in ("rmse", "maxae"):
            p = t1["sim"]["proposed"][fk][m]
            res = {n: compare(p, t1["sim"][n][fk][m]) for n in others}
            if any(v != "lower" for v in res.values()):
                ok = False
            best = min(others, key=lambda n: t1["sim"][n][fk][m]["mean"])
            word = {"lower": "wins", "tie": "ties", "higher": "loses"}[res[best]]
            bits.append(f"{paper.METRIC_LABELS[m]} {float(fk):g} Hz: proposed {_ms(p)} vs best baseline "
                        f"{paper.LABELS[best]} {_ms(t1['sim'][best][fk][m])} ({word})")
    return {"verdict": _verdict(ok), "numbers": "; ".join(bits)}


def claim2(t1: dict, threshold: float = 2.5) -> dict:
    if not {"proposed", "mfitsmc"} <= set(t1["controllers"]):
        return {"verdict": "not evaluated", "numbers": "needs proposed and mfitsmc"}
    bits, ok = [], True
    for fk in ("0.5", "1.0"):
        r = t1["sim"]["mfitsmc"][fk]["maxae"]["mean"] / t1["sim"]["proposed"][fk]["maxae"]["mean"]
        ok &= r >= threshold
        pr = t1["paper"]["mfitsmc"][fk]["maxae"] / t1["paper"]["proposed"][fk]["maxae"]
        bits.append(f"{float(fk):g} Hz: MaxAE ratio MFITSMC/proposed = {r:.2f} (paper {pr:.2f})")
    return {"verdict": _verdict(ok), "numbers": "; ".join(bits) + f"; criterion: ratio >= {threshold:g} at both"}


def claim3(t1: dict, rel: float = 0.25) -> dict:
    if not {"wo_smc", "pid_dob"} <= set(t1["controllers"]):
        return {"verdict": "not evaluated", "numbers": "needs wo_smc and pid_dob"}
    bits, ok = [], True
    for fk in FREQ_KEYS:
        for m in ("rmse", "maxae"):
            a, b = t1["sim"]["wo_smc"][fk][m], t1["sim"]["pid_dob"][fk][m]
            d = pct_change(a["mean"], b["mean"])
            close = abs(d) <= 100 * rel or compare(a, b) == "tie"
            ok &= close
            bits.append(f"{paper.METRIC_LABELS[m]} {float(fk):g} Hz: w/o SMC {a['mean']:.4f} vs PID+DOB "
                        f"{b['mean']:.4f} ({d:+.0f} %)")
    return {"verdict": _verdict(ok), "numbers": "; ".join(bits) +
            f"; criterion: within {100 * rel:.0f} % or within the seed spread, everywhere"}


def claim4(t2: dict, limit: float = 15.0) -> dict:
    """The paper: "the error increments are all within 15 %" -- an increase of at most 15 % everywhere."""
    rows = table2_rows(t2)
    worst = max(rows, key=lambda r: r["change_pct"])
    ok = all(r["change_pct"] <= limit for r in rows)
    largest_abs = max(abs(r["change_pct"]) for r in rows)
    return {"verdict": _verdict(ok), "numbers": (
        "changes two- vs single-layer: " + ", ".join(
            f"{paper.METRIC_LABELS[r['metric']]} {float(r['freq']):g} Hz {r['change_pct']:+.1f} %" for r in rows)
        + f"; largest signed change {worst['change_pct']:+.1f} % (criterion: every increase <= {limit:g} %, the "
        f"paper's 'increments'; a decrease counts as within); largest |change| {largest_abs:.1f} %")}


def claim5(eff: dict) -> dict:
    s = eff["sim"]["single_layer"]
    shares = [s[fk]["nn_share_pct"] for fk in FREQ_KEYS]
    # compare(a, b) says whether the earlier share a is lower than the next one b: "lower" is a step up
    steps = [{"lower": "up", "higher": "down", "tie": "tie"}[compare(shares[i], shares[i + 1])]
             for i in range(len(shares) - 1)]
    ok = all(c == "up" for c in steps)
    return {"verdict": _verdict(ok), "numbers": (
        "RBFNN share of u_n: " + " / ".join(f"{_ms(x, 1)} %" for x in shares) +
        " at 0.2 / 0.5 / 1 Hz (paper 21.35 / 84.59 / 95.33 %); steps: " + ", ".join(steps) +
        " (criterion: each step an increase beyond the seed spread)")}


def reason(k: int, t1: dict, t2: dict, eff: dict) -> str:
    """The likely reason a claim fails in simulation, with the numbers that support it."""
    sim = t1["sim"]
    if k == 1:
        others = [n for n in t1["controllers"] if n != "proposed"]
        beats = {n: sum(compare(sim[n][fk][m], sim["proposed"][fk][m]) == "lower"
                        for fk in FREQ_KEYS for m in ("rmse", "maxae")) for n in others}
        top = max(beats, key=beats.get)
        if top != "pid_dob":
            return (f"{paper.LABELS[top]} beats the proposed controller on {beats[top]} of 6 RMSE/MaxAE entries; "
                    "the simulated world's nonlinearity is small and smooth, so learning it gains little.")
        return (f"PID+DOB beats the proposed controller on {beats[top]} of 6 RMSE/MaxAE entries. Its nominal model (m, c, b) is the simulated plant's exact "
                "model, and what remains unknown (friction <= 0.08 N, hysteresis <= 0.05 N, the 0.3 V dead "
                "zone) are slow disturbances at the motor input, which a 150 Hz observer cancels almost "
                "completely; on the hardware the USM drive is far from an ideal mass-damper and the observer's "
                "model is not exact. The simulated world has no unmodelled actuator dynamics, so the advantage "
                "of learning the nonlinearity does not show.")
    if k == 2:
        r = [sim["mfitsmc"][fk]["maxae"]["mean"] / sim["mfitsmc"]["0.2"]["maxae"]["mean"] for fk in ("0.5", "1.0")]
        return ("MFITSMC does degrade with frequency (its MaxAE is "
                f"{r[0]:.1f}x / {r[1]:.1f}x its 0.2 Hz value at 0.5 / 1 Hz, with the largest seed spread, from "
                "spikes after the troughs where the input gain of F vanishes and the TDE stops converging), "
                "but not to 3-4x the proposed controller's: the simulated friction is smooth and small "
                "(Stribeck, 0.05-0.08 N) and has none of the sudden changes the paper blames.")
    if k == 3:
        ties = sum(compare(sim["wo_smc"][fk][m], sim["proposed"][fk][m]) == "tie"
                   for fk in FREQ_KEYS for m in ("rmse", "maxae"))
        if ties >= 3:
            return (f"w/o SMC is instead close to the proposed controller (tied on {ties} of 6 RMSE/MaxAE entries): "
                    "both share u_F and the RBFNN, the SMC adds little here; both trail PID+DOB for the reason "
                    "of claim 1.")
        worse = sum(compare(sim["pid_dob"][fk][m], sim["wo_smc"][fk][m]) == "lower"
                    for fk in FREQ_KEYS for m in ("rmse", "maxae"))
        return (f"PID+DOB is better than w/o SMC on {worse} of 6 RMSE/MaxAE entries (w/o SMC ties the proposed "
                f"controller on {ties} of 6): the two share no structure (u_F and an RBFNN against PID feedback and "
                "a model-based observer), so nothing in the simulated world makes them close.")
    if k == 4:
        return ("The two-layer membrane doubles lambda and gamma: the same force needs less indentation with a "
                "larger local stiffness, which changes every controller's loop gain; the sign and size of the "
                "change depend on the gains.")
    if k == 5:
        s = eff["sim"]["single_layer"]
        nn = [s[fk]["effort_nn"]["mean"] for fk in FREQ_KEYS]
        us = [s[fk]["effort_s"]["mean"] for fk in FREQ_KEYS]
        return ("sum|u_NN| hardly depends on frequency (" + " / ".join(f"{v:.0f}" for v in nn) + " V) while "
                "sum|u_s| grows with it (" + " / ".join(f"{v:.0f}" for v in us) + " V): rho_hat adapts from |s|, "
                "which grows with the tracking error, and the nonlinearity the RBFNN learns in the simulated "
                "world (Coulomb-level friction, bounded hysteresis) is nearly independent of speed. The "
                "paper's growing share points to a speed-dependent hardware nonlinearity the world lacks.")
    return ""


def claims(out: Path) -> dict:
    out = Path(out)
    t1 = json.loads((out / "table1.json").read_text())
    t2 = json.loads((out / "table2.json").read_text())
    eff = json.loads((out / "effort.json").read_text())
    res = {1: claim1(t1), 2: claim2(t1), 3: claim3(t1), 4: claim4(t2), 5: claim5(eff)}
    for k, v in res.items():
        v["claim"] = paper.CLAIMS[k]
        v["likely_reason"] = reason(k, t1, t2, eff) if v["verdict"] == "does not hold" else ""
    return {str(k): v for k, v in res.items()}


# --------------------------------------------------------------------------- REPORT.md


def _embeddable(files: list[str]) -> dict[str, str]:
    """Figure stem -> the file to embed in Markdown (the PNG where there is one, else the first format)."""
    out: dict[str, str] = {}
    for f in files:
        stem = Path(f).stem
        if stem not in out or Path(f).suffix == ".png":
            out[stem] = f
    return out


def write_report(out: Path, run_info: dict | None = None, extra: str = "") -> Path:
    """Write ``claims.json`` and ``REPORT.md`` from the parts' JSON files in ``out``.

    ``extra``: Markdown inserted after the claims (the tuned comparison of :mod:`experiments.fair`).
    """
    out = Path(out)
    load = lambda p: json.loads((out / f"{p}.json").read_text())  # noqa: E731
    t1, t2, eff, rob, figs = (load(p) for p in ("table1", "table2", "effort", "robustness", "figures"))
    cl = claims(out)
    jaxforce.io.write_json(out / "claims.json", cl)
    cfg = t1["config"]
    info = run_info or {}
    fig = _embeddable(figs["files"])
    emb = lambda stem: f"![{stem}]({fig[stem]})\n" if stem in fig else ""  # noqa: E731
    parts_time = {p: load(p).get("elapsed_s", float("nan")) for p in ("table1", "table2", "effort", "robustness",
                                                                        "figures")}
    L = []
    L.append("# The paper's experiments in simulation\n")
    L.append("Written by `jaxforce experiment all` (see `docs/experiments.md`). Simulated world: preset "
             f"`{cfg['world']}` (spec section 3: one-sample delay, 0.5 mN force noise, 16-bit DAC, 0.3 V dead "
             "zone), reference `0.1 (1 - cos 2 pi f t)` N, durations "
             + ", ".join(f"{d:g} s at {float(f):g} Hz" for f, d in cfg["durations_s"].items())
             + f", {len(cfg['seeds'])} noise seeds (the same seeds for every controller), dtype {cfg['dtype']}. "
             "Values are mean ± std over the seeds; the paper's are single hardware runs. Differences within the "
             "seed spread (|difference of means| <= sqrt(std_a^2 + std_b^2)) count as ties. Gain sets: "
             f"{cfg.get('label', 'defaults')}.\n")
    if cfg.get("param_files"):
        L.append("Parameter files: " + ", ".join(f"{k}: `{v}`" for k, v in cfg["param_files"].items()) + "\n")
    if info:
        done = [p for p, s in info.get("parts", {}).items() if s == "done"]
        skipped = [p for p, s in info.get("parts", {}).items() if s == "skipped"]
        redone = [p for p, s in info.get("parts", {}).items() if s == "recomputed"]
        forced = [p for p, s in info.get("parts", {}).items() if s == "forced"]
        load = info.get("loadavg_start")
        L.append(f"**Run time:** {info.get('elapsed_s', float('nan')):.1f} s wall, "
                 f"{info.get('cpu_s', float('nan')):.1f} s CPU, on {info.get('cores')} cores"
                 + (f" (1-minute load average {load:.1f} at the start: the machine was shared)" if load and load > 1.5
                    else "")
                 + f", for this invocation (parts computed from scratch: {', '.join(done) or 'none'}"
                 + (f"; reused, made by the same config: {', '.join(skipped)}" if skipped else "")
                 + (f"; computed again over another config's files: {', '.join(redone)}" if redone else "")
                 + (f"; computed again (--force): {', '.join(forced)}" if forced else "")
                 + f"), of which {info.get('sim_seconds', float('nan')):.1f} s simulation (compilation included). "
                 "Per part, when it was computed: " + ", ".join(f"{p} {t:.1f} s" for p, t in parts_time.items()) + ".\n")
    L.append("## The paper's claims\n")
    L.append("| # | claim | in simulation | deciding numbers |")
    L.append("|---|---|---|---|")
    for k, v in cl.items():
        L.append(f"| {k} | {v['claim']} | **{v['verdict']}** | {v['numbers']} |")
    L.append("")
    reasons = [(k, v) for k, v in cl.items() if v["likely_reason"]]
    if reasons:
        L.append("Likely reasons where a claim does not hold:\n")
        for k, v in reasons:
            L.append(f"- Claim {k}: {v['likely_reason']}")
        L.append("")
    if extra:
        L.append(extra)
    L.append("## Table I analogue (single-layer membrane)\n")
    L.append(table1_markdown(t1) + "\n")
    L.append(emb("errors_all"))
    L.append(emb("boxplot_errors"))
    L.append("## Table II analogue (proposed controller, single- vs two-layer membrane)\n")
    L.append(table2_markdown(t2) + "\n")
    L.append("## Control effort (proposed controller, first "
             f"{eff['window_s']:g} s)\n")
    L.append("The paper's sums are in its own drive units and sampling; compare the share, not the sums.\n")
    L.append(effort_markdown(eff) + "\n")
    L.append("## Every controller on the two-layer membrane and in the harsh world\n")
    L.append(robustness_changes_markdown(rob) + "\n")
    L.append(robustness_markdown(rob))
    L.append(emb("rmse_conditions"))
    L.append("## Figures\n")
    for stem in fig:
        L.append(emb(stem))
    others = [f for f in figs["files"] if f not in fig.values()]
    if others:
        L.append("Also written: " + ", ".join(f"`{f}`" for f in others) + ".\n")
    L.append("## Files\n")
    L.append("`table1.*`, `table2.*`, `effort.*`, `robustness.*` (JSON: every number including each seed's "
             "value; CSV; Markdown), `runs.csv` (every run's RMSE/MAE/MaxAE), `claims.json`, `figures/`, "
             "`manifest.json` (config, seeds, versions, each part's config fingerprint).\n")
    path = out / "REPORT.md"
    jaxforce.io.atomic_write_text(path, "\n".join(L))
    return path
