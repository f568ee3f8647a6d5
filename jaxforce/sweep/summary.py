"""Per-controller statistics of a point table, and their plain-text form."""

from __future__ import annotations

import math

import numpy as np

from . import status as St
from .labels import label, scale, unit
from .table import controllers_of, passed, rows_of

#: Metrics summarised (higher is worse except ``thm1_fraction``).
SUMMARY_METRICS = ("rmse", "mae", "maxae", "maxae_pct", "tv_u", "thm1_fraction")
_LISTED = 50  # indices of non-ok points listed per controller
BY_AXIS_MAX = 32  # a grid axis with at most this many values gets its pass rate per value


def _stats(x: np.ndarray, alpha: float, higher_is_worse: bool = True) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"mean": math.nan, "median": math.nan, "std": math.nan, "worst": math.nan, "cvar": math.nan, "n": 0}
    srt = np.sort(x) if higher_is_worse else np.sort(x)[::-1]
    k = max(1, int(math.ceil((1.0 - alpha) * len(x))))
    return {"mean": float(np.mean(x)), "median": float(np.median(x)), "std": float(np.std(x)),
            "worst": float(srt[-1]), "cvar": float(np.mean(srt[-k:])), "n": int(len(x))}


def by_axis(r: dict[str, np.ndarray], axis: str, ps: np.ndarray) -> list[dict]:
    """Pass rate and status counts of one controller's rows ``r`` at each value of grid column ``axis``
    (``ps``: the rows' pass mask), in the order of the values."""
    col = np.asarray(r[axis], dtype=float)
    out = []
    for v in np.unique(col):
        sel = col == v
        out.append({"value": float(v), "n_points": int(sel.sum()), "n_pass": int(ps[sel].sum()),
                    "pass_rate": float(ps[sel].mean()), "n_ok": int((r["status"][sel] == "ok").sum()),
                    "status": St.counts(r["status_code"][sel])})
    return out


def summarize(table: dict[str, np.ndarray], metric: str = "maxae", threshold: float = 0.02, alpha: float = 0.9,
              by: tuple[str, ...] = ()) -> dict:
    """Per-controller counts, pass rate and statistics.

    * ``status``: runs per simulator status name (every name of
      :data:`jaxforce.simulate.STATUS_NAMES`, zeros included); ``n_ok``,
      ``n_diverged`` (stopped by the simulator), ``n_diagnosed`` (ran to the
      end but not ok) and ``n_failed`` = not ok (their first indices in
      ``failed_points``); ``n_not_hurwitz``: points whose gains fail Property 1.
    * ``pass_rate``: the fraction of *all* points that are ok, do not fail
      Property 1 and meet ``metric <= threshold``; ``pass_rate_of_ok``: the
      same over ok points.
    * ``stats``: over the runs with metrics (all but the diverged ones, so a
      limit cycle's large error counts); ``cvar`` is the mean of the worst
      ``ceil((1 - alpha) n)`` (for ``thm1_fraction`` the lowest).
    * ``by_axis``: for each grid column of ``by`` with 2 to :data:`BY_AXIS_MAX` values, crossed with other
      axes or samples (more points than values), :func:`by_axis`: the pass rate at each of its values
      (e.g. a preload grid over an LHS of tissue: the box pass rate per preload).
    """
    out = {}
    for name in controllers_of(table):
        r = rows_of(table, name)
        code = r["status_code"]
        ok = r["status"] == "ok"
        stopped = St.is_diverged(code)
        ps = passed(r, metric, threshold)
        counts = St.counts(code)
        out[name] = {
            "n_points": int(len(code)),
            "n_ok": int(ok.sum()),
            "n_failed": int((~ok).sum()),
            "n_diverged": int(stopped.sum()),
            "n_diagnosed": int((~ok & ~stopped).sum()),
            "status": counts,
            "failed_points": r["point"][~ok][:_LISTED].tolist(),
            "n_not_hurwitz": int((r["hurwitz"] == 0).sum()),
            "criterion": f"{metric} <= {threshold:g}",
            "n_pass": int(ps.sum()),
            "pass_rate": float(ps.mean()) if len(ps) else math.nan,
            "pass_rate_of_ok": float(ps[ok].mean()) if ok.any() else math.nan,
            "cvar_alpha": alpha,
            "stats": {m: _stats(r[m][~stopped], alpha, m != "thm1_fraction") for m in SUMMARY_METRICS},
        }
        axes = {a: by_axis(r, a, ps) for a in by
                if a in r and 2 <= len(np.unique(r[a])) <= min(BY_AXIS_MAX, len(code) - 1)}
        if axes:
            out[name]["by_axis"] = axes
    return out


def _in_units(criterion: str) -> str:
    """``maxae <= 0.02`` (SI, as summary.json has it) as ``maxae <= 20 mN`` (the plots' units)."""
    metric, _, value = criterion.partition(" <= ")
    try:
        return f"{metric} <= {float(value) * scale(metric):g} {unit(metric)}"
    except ValueError:
        return criterion


def format_summary(summary: dict) -> str:
    """A plain-text table of :func:`summarize`'s output, with a WARNING line per suspect controller."""
    hdr = (f"{'controller':<12} {'points':>7} {'ok':>7} {'not ok':>7} {'pass':>7}  {'metric [unit]':<24} {'mean':>10} "
           f"{'median':>10} {'worst':>10} {'CVaR':>10}")
    lines = [hdr, "-" * len(hdr)]
    for name, s in summary.items():
        for i, (m, st) in enumerate(s["stats"].items()):
            head = (f"{name:<12} {s['n_points']:>7} {s['n_ok']:>7} {s['n_failed']:>7} {100 * s['pass_rate']:>6.1f}%"
                    if i == 0 else " " * 45)
            k = scale(m)  # the plots' units (mN for forces); summary.json keeps SI
            lines.append(f"{head}  {m + ' [' + unit(m) + ']':<24} {k * st['mean']:>10.4g} {k * st['median']:>10.4g} "
                         f"{k * st['worst']:>10.4g} {k * st['cvar']:>10.4g}")
        not_ok = ", ".join(f"{k} {v}" for k, v in s["status"].items() if v and k != "ok")
        lines.append(f"{'':<12} pass: {_in_units(s['criterion'])}, status ok and Property 1; not ok: {not_ok or 'none'}; "
                     f"statistics over the {s['n_points'] - s['n_diverged']} runs that did not diverge; "
                     f"CVaR at alpha = {s['cvar_alpha']}")
        for axis, rows in s.get("by_axis", {}).items():
            rates = ", ".join(f"{q['value']:g}: {100 * q['pass_rate']:.1f} %" for q in rows)
            lines.append(f"{'':<12} pass rate by {axis}, {label(axis)} ({rows[0]['n_points']} points each): {rates}")
        if s["n_not_hurwitz"]:
            lines.append(f"{'':<12} WARNING: {s['n_not_hurwitz']} point(s) have feedback gains that fail Property 1 "
                         "(Hurwitz): column hurwitz = 0; they never pass")
    return "\n".join(lines)
