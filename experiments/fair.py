"""The fair comparison's report section: the paper's claims with the defaults and with the tuned sets.

Reads the parts' JSON of both runs (:func:`experiments.runner.run_tuned`)
and the tuned sets' box pass rates (:func:`experiments.tuned.load_summary`).
"""

from __future__ import annotations

import json
from pathlib import Path

from . import paper, report, tuned

FREQ_KEYS = report.FREQ_KEYS


def load_summary_for(tuned_dir: Path) -> dict | None:
    """The box pass rates shown beside ``tuned_dir``'s sets: its own ``summary.json``, else that of the
    ``tissue_box`` folder beside it (``jaxforce box`` evaluates every set there, the nominal ones
    included); None if neither exists."""
    own = tuned.load_summary(tuned_dir)
    box = tuned.locate(Path(tuned_dir).parent / tuned.DEFAULT_DIR.name)  # from any working directory
    return own if own is not None or not box.is_dir() else tuned.load_summary(box)


def _t1(out: Path) -> dict:
    return json.loads((Path(out) / "table1.json").read_text())


def comparison(defaults_out: Path, tuned_out: Path, tuned_dir: Path, summary: dict | None) -> dict:
    """Both runs' claims and Table I means, and the pass rates (for ``comparison.json``)."""
    t_d, t_t = _t1(defaults_out), _t1(tuned_out)
    ctrls = t_d["controllers"]
    means = {
        label: {n: {fk: {m: t["sim"][n][fk][m]["mean"] for m in paper.METRICS} for fk in FREQ_KEYS} for n in ctrls}
        for label, t in (("defaults", t_d), ("tuned", t_t))
    }
    return {
        "tuned_dir": str(tuned_dir),
        "param_files": t_t["config"]["param_files"],
        "claims": {"defaults": report.claims(defaults_out), "tuned": report.claims(tuned_out)},
        "table1_means_N": means,
        "box_pass_rate": summary,
    }


def markdown(defaults_out: Path, tuned_out: Path, tuned_dir: Path, summary: dict | None,
             shown_above: bool = False) -> str:
    """The REPORT.md section ``Defaults and tuned gain sets``; with ``shown_above`` its box pass rates
    point to the same table in an earlier section of the report instead of repeating it."""
    c = comparison(defaults_out, tuned_out, tuned_dir, summary)
    kind = tuned.SETS.get(Path(tuned_dir).resolve().name, f"from {tuned_dir}")
    L = [f"## Defaults and tuned gain sets ({kind})\n",
         f"The same experiments with every controller's gain set tuned alike (same tuner, scenarios and budget), "
         f"read from `{tuned_dir}/<controller>/best_params.json`: "
         + ", ".join(f"`{v}`" for v in c["param_files"].values())
         + f". Files: defaults in `{defaults_out}`, tuned sets in `{tuned_out}`. "
         "Verdicts use the same criteria for both (docs/experiments.md).\n",
         "| # | claim | defaults | tuned | deciding numbers (tuned) |", "|---|---|---|---|---|"]
    for k, v in c["claims"]["defaults"].items():
        t = c["claims"]["tuned"][k]
        L.append(f"| {k} | {v['claim']} | **{v['verdict']}** | **{t['verdict']}** | {t['numbers']} |")
    L.append("")
    L.append("Table I means (single-layer membrane), defaults -> tuned, N:\n")
    ctrls = list(c["table1_means_N"]["defaults"])
    L.append("| f | error | " + " | ".join(paper.LABELS.get(n, n) for n in ctrls) + " |")
    L.append("|---|---|" + "---|" * len(ctrls))
    for fk in FREQ_KEYS:
        for m in ("rmse", "maxae"):
            cells = [f"{c['table1_means_N']['defaults'][n][fk][m]:.4f} -> {c['table1_means_N']['tuned'][n][fk][m]:.4f}"
                     for n in ctrls]
            L.append(f"| {float(fk):g} Hz | {paper.METRIC_LABELS[m]} | " + " | ".join(cells) + " |")
    L.append("")
    L.append("### Box pass rates\n")
    if summary is None:
        L.append(f"`{Path(tuned_dir) / tuned.SUMMARY}` is missing, so no pass rates are shown; it is made by "
                 f"{tuned.PRODUCE_SUMMARY.format(dir=tuned_dir)}.\n")
    elif shown_above:
        L.append(f"The table of the section above (the same `{summary['file']}`).\n")
    else:
        cases = list(dict.fromkeys(k for by in summary["pass_rate"].values() for k in by))
        L.append(f"From `{summary['file']}` (share of the box's sampled tissues with MaxAE within the threshold):\n")
        L.append("| controller | " + " | ".join(cases) + " |")
        L.append("|---|" + "---|" * len(cases))
        for n, by in summary["pass_rate"].items():
            L.append(f"| {paper.LABELS.get(n, n)} | " + " | ".join(
                f"{100 * by[k]:.0f} %" if k in by else "-" for k in cases) + " |")
        L.append("")
    return "\n".join(L)
