"""The parts of a run: each turns the cached simulations into one JSON-able dict.

``table1``, ``table2``, ``effort``, ``robustness``, ``figures``; every number
comes from the scan's accumulators (:mod:`experiments.simulations`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np

import jaxforce as jf

from . import paper
from .simulations import RunSet, Simulations
from .stats import summary

PARTS = ("table1", "table2", "effort", "robustness", "figures")


SUMMARISED = paper.METRICS + ("maxae_pct",)  # maxae_pct: jaxforce.Metrics' MaxAE in % of the 0.2 N peak


def stats_of(runs: dict[float, RunSet], metrics=SUMMARISED) -> dict[str, dict[str, dict]]:
    """``{freq: {metric: summary, "n_diverged": int}}`` (frequencies as strings for JSON)."""
    out = {}
    for f, rs in runs.items():
        d = {m: summary(rs.metrics[m]) for m in metrics}
        d["n_diverged"] = int(np.sum(rs.status != 0))
        out[str(f)] = d
    return out


def part_table1(sims: Simulations) -> dict:
    cfg = sims.cfg
    cond = cfg.conditions()[0]
    return {
        "condition": dataclasses.asdict(cond),
        "controllers": list(cfg.controllers),
        "sim": {n: stats_of(sims.condition(n, cond)) for n in cfg.controllers},
        "paper": {n: {str(f): v for f, v in paper.TABLE1[n].items()} for n in cfg.controllers},
    }


def part_table2(sims: Simulations) -> dict:
    cfg = sims.cfg
    if "proposed" not in cfg.controllers:
        raise jf.ParameterError("table2 needs the controller 'proposed' in the run")
    single, two = cfg.conditions()[:2]
    return {
        "controller": "proposed",
        "single_layer": stats_of(sims.condition("proposed", single)),
        "two_layer": stats_of(sims.condition("proposed", two)),
        "paper": {
            "single_layer": {str(f): v for f, v in paper.TABLE1["proposed"].items()},
            "two_layer": {str(f): v for f, v in paper.TABLE2_TWO_LAYER.items()},
            "change_pct": {str(f): v for f, v in paper.TABLE2_CHANGE_PCT.items()},
        },
    }


def part_effort(sims: Simulations) -> dict:
    cfg = sims.cfg
    if "proposed" not in cfg.controllers:
        raise jf.ParameterError("effort needs the controller 'proposed' in the run")
    out = {"controller": "proposed", "window_s": cfg.effort_window(), "sim": {}, "paper": {}}
    for cond in cfg.conditions()[:2]:
        runs = sims.condition("proposed", cond)
        out["sim"][cond.name] = {
            str(f): {
                "effort_nn": summary(rs.metrics["effort_nn"]),
                "effort_s": summary(rs.metrics["effort_s"]),
                "nn_share_pct": summary(100.0 * rs.metrics["nn_share"]),
            }
            for f, rs in runs.items()
        }
    out["paper"] = {
        str(f): {"effort_nn": paper.EFFORT_NN_SUM[f], "nn_share_pct": paper.EFFORT_NN_SHARE_PCT[f]}
        for f in paper.FREQS
    }
    return out


def part_robustness(sims: Simulations) -> dict:
    from .stats import format_groups, ranking, reversals

    cfg = sims.cfg
    conds = cfg.conditions()
    sim = {c.name: {n: stats_of(sims.condition(n, c)) for n in cfg.controllers} for c in conds}
    rankings, changes = {}, {}
    ref = conds[0].name
    for c in conds:
        rankings[c.name], changes[c.name] = {}, {}
        for f in paper.FREQS:
            fs = str(f)
            for m in ("rmse", "maxae"):
                st = {n: sim[c.name][n][fs][m] for n in cfg.controllers}
                groups = ranking(st)
                rankings[c.name].setdefault(fs, {})[m] = {"groups": groups, "text": format_groups(groups, paper.LABELS)}
                if c.name != ref:
                    rst = {n: sim[ref][n][fs][m] for n in cfg.controllers}
                    rev = reversals(rst, st)
                    changes[c.name].setdefault(fs, {})[m] = [list(p) for p in rev]
    return {
        "conditions": [dataclasses.asdict(c) for c in conds],
        "reference": ref,
        "controllers": list(cfg.controllers),
        "sim": sim,
        "rankings": rankings,
        "reversals": changes,
    }


def part_figures(sims: Simulations) -> dict:
    from . import figures

    cfg = sims.cfg
    fig_dir = cfg.out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    conds = cfg.conditions()
    data = {c.name: {n: sims.condition(n, c) for n in cfg.controllers} for c in conds}
    files = figures.make_all(data, cfg.controllers, fig_dir, dpi=cfg.dpi, formats=cfg.formats)
    return {"files": [str(Path(p).relative_to(cfg.out)) for p in files]}


PART_FUNCS: dict[str, Callable[[Simulations], dict]] = {
    "table1": part_table1,
    "table2": part_table2,
    "effort": part_effort,
    "robustness": part_robustness,
    "figures": part_figures,
}


