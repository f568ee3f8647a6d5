"""Tuning report: JSON (with the manifest), Markdown tables, PNG plots (loss curve, gradient norms,
gradient vs derivative-free learning curves, before vs after)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxforce.io import atomic_write_text, write_json


def _choice(c: dict | None) -> str:
    """How ``estimator = "auto"`` chose (:mod:`tuning.auto`), or nothing for a named estimator."""
    if not c:
        return ""
    s = c.get("sensitivity_max")
    worst = f"{s:.3g}" if s is not None else "not finite"
    return (f", chosen by `auto`: the start's largest relative sensitivity |dJ/dz|/J over the training set is "
            f"{worst} ({c['rough_scenarios']} of {c['scenarios']} scenarios above {c['threshold']:g})")


def _mn(v: float) -> str:
    return f"{1e3 * v:.3f}"


def _pm(d: dict, scale: float = 1e3) -> str:
    return f"{scale * d['mean']:.3f} ± {scale * d['std']:.3f}"


def check_name(rep: dict) -> str:
    """What a point's verdicts are: the ``certificate`` (float64) or the ``float32 check`` (the certificate's
    checks evaluated in float32, which certify nothing)."""
    return "certificate" if rep.get("dtype", "float64") == "float64" else "float32 check"


def _passes(c: dict) -> dict:
    """A point's verdict per set and on ``both`` (reports written before ``passes``: the combined one only)."""
    return c.get("passes") or {"both": c.get("certified")}


def picked_sentence(rep: dict) -> str:
    """Which gradient iterate the tuner returns and what that choice checked (the training worlds only)."""
    chk = check_name(rep)
    cand = rep.get("candidates_pass") or rep.get("candidates_certified") or {}
    listed = ", ".join(f"{k}: {v}" for k, v in cand.items())
    if str(rep["picked"]).startswith("start"):
        return (f"Gradient tuner's point: the START point: no iterate passes the {chk} on the training worlds "
                f"({listed}).")
    return (f"Gradient tuner's point: the `{rep['picked']}` iterate, the lower training objective of the iterates "
            f"that pass the {chk} on the training worlds ({listed}); the held-out worlds are checked in the "
            "table below.")


def recommended_sentence(rep: dict) -> str:
    """Which point ``best_params.json`` holds and the rule (pass on both sets, then the training objective)."""
    chk = check_name(rep)
    s = (f"Recommended (`best_params.json`): **{rep.get('recommended')}**: of start, gradient tuner (`tuned`) and "
         f"baseline, the lowest exact-sign training objective among the points that pass the {chk} on both the "
         "training and the held-out worlds (the start when none does); held-out objectives are reported, never "
         "used to choose.")
    return s if chk == "certificate" else s + " Not certified: float32 run, re-check in float64."


def certified_summary(rep: dict) -> str:
    """One line: each point's verdict on every training and held-out world."""
    cert = rep["certification"]
    pts = [w for w in ("start", "tuned", "baseline") if w in cert]
    rmax = rep.get("radius_max")
    margin = f", sampled-loop radii <= {rmax:g}" if rmax is not None else ""
    if check_name(rep) == "certificate":
        return (f"Certified (nominal report and every training and held-out world{margin}): "
                + ", ".join(f"{w} {cert[w].get('certified')}" for w in pts) + ".")
    return (f"Certified: nothing (float32 run). The float32 check on every training and held-out world{margin}: "
            + ", ".join(f"{w} {_passes(cert[w]).get('both')}" for w in pts) + ".")


def console_lines(rep: dict) -> list[str]:
    """The CLI's summary lines: per point and set the metrics and that set's verdict, per point the verdict
    on both sets, and the START note when no gradient iterate passes on the training worlds."""
    cert, chk, L = rep["certification"], check_name(rep), []
    for which in [w for w in ("start", "tuned", "baseline") if w in cert]:
        c = cert[which]
        ps = _passes(c)
        for sname, sset in c["sets"].items():
            sp = sset["spread"]
            L.append(f"{which:>8} {sname:>8}: loss {sset['loss']:.4g}  RMSE {1e3 * sp['rmse']['mean']:.3f} mN  "
                     f"MaxAE {1e3 * sp['maxae']['mean']:.3f} mN (worst {1e3 * sp['maxae_worst']['mean']:.3f})  "
                     f"worst radius {sset['radius']['max']:.4f}  passes the {chk} on {sname} worlds: "
                     f"{ps.get(sname, '-')}")
        if chk == "certificate":
            L.append(f"{which:>8}: certified (nominal report, every train and heldout world): {c.get('certified')}")
        else:
            L.append(f"{which:>8}: float32 check on every train and heldout world: {ps.get('both')}; "
                     "certified: no (float32 run, re-check in float64)")
    if str(rep.get("picked", "")).startswith("start"):
        L.append(f"gradient tuner: no iterate passed the {chk} on the training worlds; its point is the START point")
    return L


def markdown(rep: dict) -> str:
    L = [f"# Tuning report: {rep['name']}", ""]
    L.append(f"Controller `{rep['controller']}`; tuned: {', '.join(f'`{n}`' for n in rep['tuned'])}. "
             f"Seed {rep['seed']}, dtype {rep['dtype']}.")
    t = rep["timing"]
    L.append(f"Training set: {rep['n_train']} scenarios; held-out set: {rep['n_heldout']} scenarios "
             f"(other membranes and noise seeds). Wall time {t['total_s']:.1f} s "
             f"(gradient tuner {t['tune_s']:.1f} s, baseline {t.get('baseline_s', 0):.1f} s, "
             f"certification {t['certify_s']:.1f} s).")
    L.append(f"Gradient estimator: `{rep.get('estimator', 'pathwise')}`{_choice(rep.get('estimator_choice'))}. "
             "Skipped (non-finite) steps: "
             f"{rep['optimizer']['skipped']}. Steps whose gradient was clipped to norm {rep.get('clip_norm')}: "
             f"{rep.get('clipped_steps', 0)} of {len(rep['history'])} (the plotted norms are the raw ones).")
    for k, (side, b) in (rep.get("bounds_hit") or {}).items():
        L.append(f"`{k}` ends pinned at its {side} bound {b:g}: the bounded transform's sigmoid is saturated "
                 "there, so its z-gradient vanishes; widen the bound if the optimum lies beyond it.")
    if (rep.get("gradient_spikes") or {}).get("hint"):
        L.append(rep["gradient_spikes"]["hint"])
    if rep.get("certification_note"):
        L.append(f"**{rep['certification_note']}**")
    L.append(f"{picked_sentence(rep)} {recommended_sentence(rep)}")
    base = rep.get("params_baseline")
    L += ["", "## Parameters", "", "| parameter | start | tuned (gradient) | derivative-free baseline |",
          "|---|---|---|---|"]
    fmt = lambda v: "-" if v is None else (f"{v:.5g}" if isinstance(v, float) else f"array({np.size(v)})")
    for k in rep["tuned"]:
        a, b = rep["params_start"][k], rep["params_tuned"][k]
        L.append(f"| `{k}` | {fmt(a)} | {fmt(b)} | {fmt(base[k]) if base else '-'} |")
    L += ["", "## Before vs after (exact sign, boundary 0)", "",
          "Mean ± std over noise seeds of the scenario-mean; forces in mN. `loss` is the configured objective "
          "(with `transform = \"log\"`: the mean of log J_i).", "",
          "| set | params | loss | RMSE | MaxAE (mean) | MaxAE (worst) | diverged | "
          f"passes the {check_name(rep)} on this set's worlds |", "|---|---|---|---|---|---|---|---|"]
    for which in ("start", "tuned", "baseline"):
        c = rep["certification"].get(which)
        if not c:
            continue
        ps = _passes(c)
        for sname, s in c["sets"].items():
            sp = s["spread"]
            L.append(f"| {sname} | {which} | {s['loss']:.4g} | {_pm(sp['rmse'])} | {_pm(sp['maxae'])} | "
                     f"{_pm(sp['maxae_worst'])} | {sp['diverged']}/{sp['n_scenarios']} | {ps.get(sname, '-')} |")
    L += ["", certified_summary(rep)]
    L += ["", "Per frequency (held-out, mean over scenarios, mN):", "", "| f (Hz) | params | RMSE | MaxAE | worst MaxAE |",
          "|---|---|---|---|---|"]
    for which in ("start", "tuned", "baseline"):
        c = rep["certification"].get(which, {}).get("sets", {}).get("heldout")
        if c:
            for f, v in c["by_frequency"].items():
                L.append(f"| {f} | {which} | {_mn(v['rmse'])} | {_mn(v['maxae'])} | {_mn(v['maxae_worst'])} |")
    cmp_ = rep.get("comparison")
    if cmp_:
        L += ["", "## Gradient tuner vs derivative-free baseline", ""]
        if rep.get("estimator") == "zero_order":  # differentiates nothing: every simulation is a forward run
            cost = "the zero_order estimator's runs are forward runs, so each simulation costs one forward run"
        else:
            cost = (f"a differentiated run is counted as one simulation although it costs about "
                    f"{cmp_.get('grad_cost_ratio', float('nan')):.2f}x a forward run: see `bench.json`")
        L.append(f"Budget: {cmp_['budget_sims']} simulations each (one scenario run = one simulation; {cost}).")
        L.append("")
        L.append("| method | final exact objective (train) | sims | wall (s) |")
        L.append("|---|---|---|---|")
        L.append(f"| gradient (Adam) | {cmp_['grad_final']:.4g} | {cmp_['grad_sims']} | {cmp_['grad_wall_s']:.1f} |")
        L.append(f"| {cmp_['method']} | {cmp_['base_final']:.4g} | {cmp_['base_sims']} | {cmp_['base_wall_s']:.1f} |")
        L.append("")
        L.append(cmp_["verdict"])
    g = rep.get("gradcheck")
    if g:
        L += ["", "## Gradient check at the start point", ""]
        for k, v in g.items():
            L.append(f"* {k}: {'PASS' if v['ok'] else 'FAIL'} (max rel err {max(r['rel_err'] for r in v['rows']):.2e}, "
                     f"h = {v['h']:g})")
    gn = rep.get("grad_norms")
    if gn:
        L += ["", "## Gradient norms per parameter over the run (of the z-gradient)", "",
              "| parameter | first | median | max | last |", "|---|---|---|---|---|"]
        for k, v in gn.items():
            L.append(f"| `{k}` | {v['first']:.3g} | {v['median']:.3g} | {v['max']:.3g} | {v['last']:.3g} |")
    L += ["", "## Stability of the tuned gains", "", "```", rep.get("stability_table", ""), "```", ""]
    L.append("Files: `best_params.json` (the recommended point; use with `--params`), `gradient_params.json` "
             "(the gradient tuner's), `baseline_params.json` (the derivative-free baseline's), `report.json`, "
             "`loss.png`, `comparison.png`, "
             "`before_after.png`, `checkpoint.npz`.")
    return "\n".join(L) + "\n"


def plots(rep: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = rep["history"]
    fig = history_figure(h, rep.get("clip_norm"), rep.get("bounds_hit", {}), plt)
    fig.savefig(out / "loss.png")
    plt.close(fig)
    cmp_ = rep.get("comparison")
    if cmp_:
        fig, ax = plt.subplots(figsize=(5, 3.2), dpi=80)
        ax.plot(cmp_["grad_curve"]["sims"], cmp_["grad_curve"]["loss"], "o-", label="gradient (Adam)")
        ax.plot(cmp_["base_curve"]["sims"], cmp_["base_curve"]["loss"], "s-", label=cmp_["method"])
        ax.set_xlabel("simulations used"), ax.set_ylabel("train objective, exact sign")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "comparison.png")
        plt.close(fig)
    cert = rep["certification"]
    names = [w for w in ("start", "tuned", "baseline") if w in cert]
    sets = list(cert["start"]["sets"])
    fig, ax = plt.subplots(1, 2, figsize=(8, 3), dpi=80)
    for j, metric in enumerate(("rmse", "maxae")):
        for i, w in enumerate(names):
            vals = [1e3 * cert[w]["sets"][s]["spread"][metric]["mean"] for s in sets]
            errs = [1e3 * cert[w]["sets"][s]["spread"][metric]["std"] for s in sets]
            ax[j].bar(np.arange(len(sets)) + 0.27 * i, vals, 0.27, yerr=errs, label=w)
        ax[j].set_xticks(np.arange(len(sets)) + 0.27), ax[j].set_xticklabels(sets)
        ax[j].set_ylabel(f"{metric} (mN)")
    ax[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "before_after.png")
    plt.close(fig)


def history_figure(h: list, clip_norm: float | None, bounds_hit: dict, plt):
    """Tuning history: batch loss, exact-sign training objective and its best so far (mN); gradient norms
    with the clip level and a note on clipped steps; per-parameter trajectories relative to the start,
    with a note for a parameter pinned at a bound."""
    it = np.array([r["iteration"] for r in h])
    loss = np.array([np.nan if r["loss"] is None else r["loss"] for r in h], dtype=float)
    fig, ax = plt.subplots(1, 3, figsize=(13.5, 3.6), dpi=80)
    ax[0].plot(it, loss, lw=1, label="batch loss (smoothed sign)")
    ev = [(r["iteration"], r["eval_exact"]) for r in h if "eval_exact" in r]
    if ev:
        e_it, e_v = map(np.array, zip(*ev))
        ax[0].plot(e_it, e_v, "o-", ms=3, label="training objective, exact sign")
        ax[0].step(e_it, np.minimum.accumulate(e_v), where="post", color="k", lw=1.5, label="best so far (exact)")
    else:
        fin = np.where(np.isfinite(loss), loss, np.inf)
        ax[0].step(it, np.minimum.accumulate(fin), where="post", color="k", lw=1.5, label="best so far (batch)")
    ax[0].set_xlabel("iteration"), ax[0].set_ylabel("objective (force terms in mN)"), ax[0].legend(fontsize=7)
    keys = list(h[0]["grad_norm"])
    for k in keys:
        v = [r["grad_norm"].get(k) for r in h]
        ax[1].semilogy(it, [np.nan if x is None else max(x, 1e-12) for x in v], lw=1, label=k)
    tot = [r.get("grad_norm_total") for r in h]
    if any(t is not None for t in tot):
        ax[1].semilogy(it, [np.nan if t is None else max(t, 1e-12) for t in tot], "k-", lw=1.5, label="total")
    notes = []
    if clip_norm:
        ax[1].axhline(clip_norm, color="r", ls="--", lw=1, label=f"clip_norm = {clip_norm:g}")
        n_clip = sum(bool(r.get("clipped")) for r in h)
        if n_clip:
            notes.append(f"{n_clip} of {len(h)} steps clipped: the update uses the gradient rescaled to norm "
                         f"{clip_norm:g}; the curves show the raw norms")
    n_skip = sum(bool(r.get("skipped")) for r in h)
    if n_skip:
        notes.append(f"{n_skip} non-finite steps skipped (not plotted)")
    if notes:
        ax[1].text(0.02, 0.02, "\n".join(notes), transform=ax[1].transAxes, fontsize=6.5, va="bottom",
                   bbox=dict(fc="w", ec="0.7", alpha=0.85))
    ax[1].set_xlabel("iteration"), ax[1].set_ylabel("|dL/dz| (per parameter, raw)"), ax[1].legend(fontsize=6)
    vals = [r.get("values", {}) for r in h]
    names = list(vals[0]) if vals and vals[0] else []
    for k in names:
        v = np.array([x.get(k, np.nan) for x in vals], dtype=float)
        ax[2].plot(it, v / v[0] if v[0] else v, lw=1.2, label=k)
    pinned = [f"{k} pinned at its {side} bound {b:g}: sigmoid saturated, its z-gradient vanishes there"
              for k, (side, b) in bounds_hit.items()]
    if pinned:
        ax[2].text(0.02, 0.02, "\n".join(pinned), transform=ax[2].transAxes, fontsize=6.5, va="bottom",
                   bbox=dict(fc="w", ec="0.7", alpha=0.85))
    ax[2].set_xlabel("iteration"), ax[2].set_ylabel("scalar parameter / start value"), ax[2].set_yscale("log")
    if names:
        ax[2].legend(fontsize=6)
    fig.tight_layout()
    return fig


def write(rep: dict, out: Path) -> None:
    write_json(out / "report.json", rep)
    atomic_write_text(out / "report.md", markdown(rep))
    plots(rep, out)
