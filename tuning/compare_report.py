"""The comparison's report: ``compare.md`` (tables, targets, the machine) and ``compare.png`` (training and
held-out objective against simulations used, median and IQR band), from a ``compare.json`` result
(:mod:`tuning.compare`). Pure functions of that dict: ``--merge`` and a resumed study redraw them alike.
"""

from __future__ import annotations

import math
from pathlib import Path


def markdown(res: dict) -> str:
    m = res["meta"]
    L = ["# Gradient estimators vs pycma at equal simulations", "",
         f"`{m['command']}` — seeds {m['seeds']}, {m['wall_s'] / 60:.1f} min wall, {m.get('cpu_s', 0) / 60:.1f} "
         f"min of CPU time, on {machines(res)} (load average {m['load_start']:.1f} at the start, "
         f"{m.get('load_end', float('nan')):.1f} at the end). Versions and configs: `compare.json` (manifest)."
         + _kept(res)
         + (f" **Not run yet: {', '.join(m['not_run'])}** (the same command runs them and keeps the problems "
            "done)." if m.get("not_run") else ""),
         "",
         "Scale (reduced so that the whole study fits about half an hour of one core): each problem's config in "
         "`tuning/configs/compare/`; budget = simulations (scenario runs) per run, a gradient step counting its "
         "estimator's runs plus the guard's forward batch. Objective: mean over scenarios of 1e3 (RMSE + MaxAE) "
         "in mN (robust: the mean of log of it). Final values: median [25 %, 75 %] over seeds of the current "
         "point (gradient: the iterate; pycma: the distribution mean) at the end of the budget. "
         "`x fwd`: one step's wall time over one forward pass of the training batch (both over the seeds at "
         "once); `per sim`: the same per simulation counted, in forward-run equivalents. `reach`: median "
         "simulations until the training objective is at or below pycma's final median (inf: never). "
         "`vs pycma`: the relative difference of the medians, with its 90 % interval in brackets where "
         "recorded (bootstrap over the paired seeds, `tuning.compare.relative_median_interval`): an "
         "interval that holds 0 means this many seeds do not tell the two medians apart.", ""]
    for name, p in res["problems"].items():
        L += [f"## {name}: {p['n_scalars']} scalars, {p['n_train']} training / {p['n_heldout']} held-out "
              f"scenarios, budget {p['budget']} simulations", "",
              f"Start: train {p['start']['train']:.4g}, held-out {p['start']['heldout']:.4g}. Pathwise gradient "
              f"({p['cost']['grad_mode']}): {p['cost']['grad_ratio']:.2f}x a forward pass of the batch "
              f"({p['cost']['batch']} scenarios){_iqr(p['cost'])}.", "", *_surrogate(p),
              "| method | sims/step | steps | x fwd | per sim | final train | final held-out | reach | vs pycma "
              "(train / held-out) | target |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        for meth, r in p["methods"].items():
            if "final" not in r:
                L.append(f"| {meth} | - | - | - | - | {r.get('error')} | | | | |")
                continue
            f = r["final"]
            fmt = lambda d: f"{d['median']:.4g} [{d['q25']:.4g}, {d['q75']:.4g}]"
            t = p.get("targets", {}).get(meth)
            cost = (f"{r['step_cost_x_forward_batch']:.2f} | {r['cost_per_sim_forward_equiv']:.2f}"
                    if "step_cost_x_forward_batch" in r else "- | 1 (forward runs)")
            vs = (f"{100 * t['rel_train']:+.1f} %{_ci(t, 'ci_train')} / {100 * t['rel_heldout']:+.1f} %"
                  f"{_ci(t, 'ci_heldout')}") if t else "-"
            reach = f"{t['reach_sims']:.0f}" if t else "-"
            L.append(f"| {_label(meth, r)} | {r['sims_per_step']} | {r['steps']} | {cost} | {fmt(f['train'])} | "
                     f"{fmt(f['heldout'])} | {reach} | {vs} | {('met' if t['met'] else 'not met') if t else '-'} |")
        extra = []
        for meth in ("alpha_order", "trimmed"):
            r = p["methods"].get(meth, {})
            if "alpha_mean" in r:
                extra.append(f"alpha_order: mean first-order weight {r['alpha_mean']:.2f}, robustness fallback in "
                             f"{100 * r['fallback_mean']:.0f} % of scenario-steps")
            if "trimmed_mean" in r:
                extra.append(f"trimmed: {100 * r['trimmed_mean']:.0f} % of scenario-steps left out")
        if extra:
            L += ["", "; ".join(extra) + "."]
        L.append("")
    L += ["Targets: 6-D: median final objective within 1 % of pycma's or better on training and held-out; "
          "highdim: reach pycma's final training objective within budget/5 simulations with held-out no worse. "
          "The plot `compare.png` shows medians and IQR bands against simulations used.", ""]
    return "\n".join(L)


def _label(meth: str, r: dict) -> str:
    """The method's row name; ``auto`` says what it chose and from what (:mod:`tuning.auto`)."""
    c = r.get("estimator_choice")
    if not c:
        return meth
    s = c["sensitivity_max"]
    why = f"max \\|dJ/dz\\|/J {s:.3g}" if s is not None else "a non-finite start"
    same = f", the {r['same_run_as']} run" if r.get("same_run_as") else ""
    return f"{meth} -> {c['estimator']} ({why}{same})"


def _ci(t: dict, key: str) -> str:
    """`` [lo, hi]`` in per cent from a target row's bootstrap interval, or nothing for files without one."""
    ci = t.get(key)
    return f" [{100 * ci[0]:+.1f}, {100 * ci[1]:+.1f}]" if ci else ""


def machines(res: dict) -> str:
    """The machine(s) a study ran on, from its meta (``os.cpu_count()``) and manifest (platform); a merged
    study names each part's machine once."""
    runs = [(q["meta"], q["manifest"]) for q in res.get("parts", [])] or [(res["meta"], res["manifest"])]
    names = dict.fromkeys(_machine(meta, man) for meta, man in runs)
    return " and ".join(names)


def _machine(meta: dict, man: dict) -> str:
    n = meta.get("cpu_count")
    platform = man.get("versions", {}).get("platform", "platform not recorded")
    return f"{n} CPUs ({platform})" if n else f"an unrecorded number of CPUs ({platform})"


def _kept(res: dict) -> str:
    """The sentence on problems kept from an earlier run of the same study, where there were any."""
    kept = res["meta"].get("kept")
    if not kept:
        return ""
    was = res.get("earlier", {}).get("meta", {})
    return (f" Kept from an earlier run of this study (`{was.get('command', '?')}`, "
            f"{was.get('wall_s', math.nan) / 60:.1f} min wall): {', '.join(kept)}; the times above are this run's.")


def _surrogate(p: dict) -> list[str]:
    """The note on a surrogate training objective of the gradient methods, where one was given."""
    g = p.get("gradient_objective")
    if not g:
        return []
    own = p["config"]["objective"]
    what = ", ".join(f"`{k} = {v:g}`" if isinstance(v, float) else f"`{k} = {v}`"
                     for k, v in g.items() if v != own.get(k))
    return [f"**The gradient methods trained on a surrogate** ({what}); every value below, pycma's "
            "included, is the problem's own objective.", ""]


def _iqr(cost: dict) -> str:
    """The ratio's interquartile range over timing rounds, where the run recorded it."""
    if "grad_ratio_iqr" not in cost:
        return ""
    lo, hi = cost["grad_ratio_iqr"]
    return f" (median of {cost['timing_rounds']} alternating rounds, IQR {lo:.2f}-{hi:.2f}x)"


def plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    probs = list(res["problems"])
    # constrained layout: the labels, titles and the suptitle get their room whatever the number of problems
    fig, axes = plt.subplots(2, len(probs), figsize=(4.6 * len(probs), 6.4), dpi=90, squeeze=False,
                             layout="constrained")
    for j, name in enumerate(probs):
        p = res["problems"][name]
        log = p["config"]["objective"]["transform"] == "log"
        for i, which in enumerate(("train", "heldout")):
            ax = axes[i, j]
            for meth, r in p["methods"].items():
                if "final" not in r:
                    continue
                v = np.asarray(r[which], float)
                med, lo, hi = np.median(v, 1), np.percentile(v, 25, 1), np.percentile(v, 75, 1)
                style = dict(lw=2.2, color="k") if meth == "cmaes" else dict(lw=1.4)
                line, = ax.plot(r["sims"], med, label="pycma CMA-ES" if meth == "cmaes" else meth, **style)
                ax.fill_between(r["sims"], lo, hi, color=line.get_color(), alpha=0.15)
            ax.axvline(p["budget"] / 5, color="0.6", ls=":", lw=1)
            ax.set_xlabel("simulations used (scenario runs)")
            unit = "mean log(J / 1 mN)" if log else "J = RMSE + MaxAE (mN)"
            ax.set_ylabel(f"{'training' if which == 'train' else 'held-out'}\n{unit}")  # two lines: fits the axes
            ax.set_title(f"{name} ({p['n_scalars']} scalars), {'training' if which == 'train' else 'held-out'}",
                         fontsize=9)
            ax.grid(alpha=0.3)
        axes[0, j].legend(fontsize=7)
    fig.suptitle("median and interquartile range over seeds; dotted: budget / 5", fontsize=9)
    fig.savefig(path)
    plt.close(fig)
