"""The point table: one row per (controller, point), columns as in docs/sweeps.md ("Outputs")."""

from __future__ import annotations

import numpy as np

from . import status as St
from .config import METRIC_FIELDS
from .plan import SweepPlan, hurwitz_column

#: Columns holding text and integers (every other column is float).
STR_COLUMNS = ("controller", "status", "reason")
INT_COLUMNS = ("point", "seed", "hurwitz", "status_code", "status_step")


def point_table(p: SweepPlan, results: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The table of a plan's per-controller chunk results.

    Columns: ``controller``, ``point``, the design's parameter columns,
    ``seed``, the metrics (NaN where the run diverged: the simulator stopped
    counting, so partial sums would mislead; kept for diagnosed classes such
    as a limit cycle, which ran to the end; ``thm1_fraction`` NaN for a
    controller without the adaptive SMC, where Theorem 1 does not apply), ``hurwitz`` (Property 1 of the
    feedback gains: 1/0, -1 where the controller has none), ``status``
    (``ok``, ``diverged`` or the diagnosed class, :mod:`jaxforce.sweep.status`),
    ``status_code``, ``status_step`` (the step where the status began, -1 if
    ok) and ``reason`` (the simulator's name of the code).
    """
    cols: dict[str, list] = {}
    n = p.design.n
    names = St.names()
    from ..analysis.stability import theorem1_applies

    for name, ctrl, params in p.controllers:
        res = results[name]
        na = () if theorem1_applies(ctrl) else ("thm1_fraction",)
        code = np.asarray(res["status_code"]).astype(np.int64)
        stopped = St.is_diverged(code)
        add = lambda k, v: cols.setdefault(k, []).append(v)
        add("controller", np.full(n, name))
        add("point", np.arange(n))
        for j, c in enumerate(p.design.names):
            add(c, p.design.values[:, j])
        add("seed", p.design.seeds)
        for m in METRIC_FIELDS:
            add(m, np.where(stopped | (m in na), np.nan, np.asarray(res[m], dtype=float)))
        add("hurwitz", hurwitz_column(p.design, p.targets, params))
        add("status", np.array([St.label(c) for c in code], dtype=object).astype(str))
        add("status_code", code)
        add("status_step", np.where(code == St.ok_code(), -1, res["status_step"]).astype(np.int64))
        add("reason", np.array([names.get(int(c), f"status {int(c)}") for c in code], dtype=object).astype(str))
    return {k: np.concatenate(v) for k, v in cols.items()}


def rows_of(table: dict[str, np.ndarray], controller: str) -> dict[str, np.ndarray]:
    """The rows of one controller."""
    sel = table["controller"] == controller
    return {k: v[sel] for k, v in table.items()}


def controllers_of(table: dict[str, np.ndarray]) -> list[str]:
    """The table's controllers, in order of appearance."""
    return list(dict.fromkeys(table["controller"].tolist()))


def passed(rows: dict[str, np.ndarray], metric: str, threshold: float) -> np.ndarray:
    """Per row: ok, gains not failing Property 1, and ``metric <= threshold`` (a non-ok run never passes)."""
    vals = np.nan_to_num(np.asarray(rows[metric], dtype=float), nan=np.inf)
    return (rows["status"] == "ok") & (rows["hurwitz"] != 0) & (vals <= threshold)
