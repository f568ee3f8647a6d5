"""A two-set gain schedule on the tissue's damping ``a_hc``: what switching sets buys over one set.

The oracle map shows each controller's main gain following ``a_hc`` (docs/tissue-box.md): lightly
damped tissue takes the defaults' high gains, damped tissue the robust set's low ones. This measures
the simplest schedule built on that: set ``low`` (default: the shipped defaults) where
``a_hc <= a_switch``, set ``high`` (default: the robust box set) above.

* ``a_switch`` is chosen on the oracle map's points (``map.json``: both sets' MaxAE per point), and the
  schedule is then measured on the box sample (2048 points, seed 2026, another sample), with
  :func:`tuning.tissue.box.evaluate` for both sets.
* The schedule uses each tissue's true ``a_hc``, which the controller does not measure; a schedule on
  an *estimated* ``a_hc`` would also carry the estimate's errors. It is a measurement, not a gain set
  to ship.
* Its certificate is the frozen one: the linearised loop of the set in use at each sampled membrane
  (:func:`tuning.tissue.stable_share.radii_on`). Switching between two stable loops is not proven
  stable by that, and the run never switches (each tissue uses one set).

Usage::

    python -m tuning.tissue.schedule [--map tuning/results/tissue_box/map] [--controllers proposed,...]
        [--lhs 2048 --seed 2026] [--out tuning/results/tissue_box/schedule]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from jaxforce import ParameterError

from . import box as boxmod
from . import oracle

DEFAULT_MAP = "tuning/results/tissue_box/map"
DEFAULT_OUT = "tuning/results/tissue_box/schedule"


def schedule_mask(a_hc: np.ndarray, low: np.ndarray, high: np.ndarray, a_switch: float) -> np.ndarray:
    """Per point, ``low[i]`` where ``a_hc[i] <= a_switch``, else ``high[i]`` (any per-point arrays)."""
    a = np.asarray(a_hc, float)
    return np.where(a <= a_switch, np.asarray(low), np.asarray(high))


def best_switch(a_hc: np.ndarray, pass_low: np.ndarray, pass_high: np.ndarray) -> tuple[float, float]:
    """The switch ``a_switch`` with the highest pass rate of :func:`schedule_mask`, and that rate.

    Candidates: below every point (all ``high``), each midpoint between consecutive distinct ``a_hc``
    values, and above every point (all ``low``); ties keep the lowest switch."""
    a = np.asarray(a_hc, float)
    u = np.unique(a)
    cands = np.concatenate([[u[0] - 1.0], (u[:-1] + u[1:]) / 2, [u[-1] + 1.0]])
    rates = [float(np.mean(schedule_mask(a, pass_low, pass_high, t))) for t in cands]
    i = int(np.argmax(rates))
    return float(cands[i]), rates[i]


def run(map_dir: str | Path = DEFAULT_MAP, controllers: Sequence[str] | None = None,
        sample: boxmod.BoxSample | None = None, progress: bool = False) -> dict:
    """Choose each controller's switch on the map and measure the schedule on ``sample``.

    Returns ``{"map", "sample", "controllers": {name: {...}}}`` with, per controller, the switch, the
    pass rates on the map (robust set, schedule, oracle) and on the sample (defaults, robust set,
    schedule), and the share of the sample where the robust set's, and the set in use's, linearised loop is
    unstable (sampled-loop radius above 1 at any of the certificate's forces)."""
    from .stable_share import radii_on

    sample = sample or boxmod.BoxSample()
    f = Path(map_dir) / "map.json"
    if not f.is_file():
        raise ParameterError(f"schedule: --map {str(map_dir)!r} holds no map.json; allowed: a folder written by "
                             "jaxforce map")
    res = json.loads(f.read_text())
    names = list(controllers or res["controllers"])
    for c in names:
        if c not in res["controllers"]:
            raise ParameterError(f"schedule: controller = {c!r} is not in {str(f)!r}; allowed: "
                                 f"{list(res['controllers'])}")
    sample.check()
    a_map = np.asarray(res["design"]["columns"]["membrane.a_hc"], float)
    robust = {c: str(oracle.robust_params_file(c, res.get("robust_set", "best"))) for c in names}
    ev_def = boxmod.evaluate(sample, {}, names, progress=progress)
    ev_rob = boxmod.evaluate(sample, robust, names, progress=progress)
    tab = ev_def["table"]
    out = {"map": str(f), "sample": {"n": sample.n, "seed": sample.seed, "freq": sample.freq,
                                     "duration": sample.duration, "world": sample.world},
           "commands": {"defaults": ev_def["command"], "robust": ev_rob["command"]}, "controllers": {}}
    for c in names:
        r = res["controllers"][c]
        ok = lambda m: np.nan_to_num(np.asarray(m, float), nan=math.inf) <= boxmod.PASS_THRESHOLD
        a_switch, rate_map = best_switch(a_map, ok(r["default"]), ok(r["robust"]))
        sel = np.asarray(tab["controller"]) == c
        a = np.asarray(tab["membrane.a_hc"], float)[sel]
        p_def, p_rob = boxmod.pass_mask(ev_def["table"], c), boxmod.pass_mask(ev_rob["table"], c)
        lam = np.asarray(tab["membrane.lam"], float)[sel]
        nu = np.asarray(tab["membrane.nu"], float)[sel]
        gamma = 1.5 * a * lam
        r_rob = radii_on(c, robust[c], lam, gamma, nu)
        radius = schedule_mask(a, radii_on(c, "default", lam, gamma, nu), r_rob, a_switch)
        out["controllers"][c] = {
            "low": "defaults", "high": robust[c], "a_switch": a_switch,
            "map": {"robust": float(np.mean(ok(r["robust"]))), "schedule": rate_map,
                    "oracle": float(np.mean(ok(r["oracle"])))},
            "sample": {"defaults": float(p_def.mean()), "robust": float(p_rob.mean()),
                       "schedule": float(np.mean(schedule_mask(a, p_def, p_rob, a_switch))),
                       "share_low": float(np.mean(a <= a_switch))},
            "unstable_share": {"robust": float(np.mean(r_rob > 1.0)), "schedule": float(np.mean(radius > 1.0))},
        }
    return out


def markdown(out: dict, argv: Sequence[str] = ()) -> str:
    s = out["sample"]
    L = ["# Two-set schedule on the tissue's damping a_hc", "",
         f"Command: `{' '.join(argv)}`" if argv else "", "",
         "Schedule: the shipped defaults where a_hc <= a_switch, the robust box set above. a_switch is "
         f"chosen on the oracle map's points ({out['map']}); the schedule is measured on the box sample "
         f"({s['n']}-point LHS, seed {s['seed']}, {s['freq']:g} Hz, {s['duration']:g} s, world {s['world']}). "
         "It uses each tissue's true a_hc, which the controller does not measure; a schedule on an estimate "
         "would also carry the estimate's errors. It is a measurement, not a set to ship.", "",
         "| controller | a_switch [s/m] | map: robust / schedule / oracle | sample: defaults / robust / "
         "schedule | sample share on the defaults | linearised loop unstable: robust / schedule |",
         "|---|---|---|---|---|---|"]
    pct = lambda v: f"{100 * v:.1f} %"
    for c, r in out["controllers"].items():
        m, p = r["map"], r["sample"]
        L.append(f"| {c} | {r['a_switch']:.1f} | {pct(m['robust'])} / {pct(m['schedule'])} / {pct(m['oracle'])} | "
                 f"{pct(p['defaults'])} / {pct(p['robust'])} / **{pct(p['schedule'])}** | {pct(p['share_low'])} | "
                 f"{pct(r['unstable_share']['robust'])} / {pct(r['unstable_share']['schedule'])} |")
    L += ["", f"Defaults sweep: `{out['commands']['defaults']}`", "", f"Robust-set sweep: `{out['commands']['robust']}`"]
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded

    return guarded("python -m tuning.tissue.schedule", lambda: _main(argv))


def _main(argv) -> int:
    import sys

    ap = argparse.ArgumentParser(prog="python -m tuning.tissue.schedule", description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", default=DEFAULT_MAP, help=f"folder of a jaxforce map run (default {DEFAULT_MAP})")
    ap.add_argument("--controllers", default=None, help="comma-separated (default: every controller of the map)")
    ap.add_argument("--lhs", type=int, default=2048, help="points of the box sample (default 2048)")
    ap.add_argument("--seed", type=int, default=2026, help="sampler and noise seed of the box sample (default 2026)")
    ap.add_argument("--freq", type=float, default=0.5, help="reference frequency, Hz (default 0.5)")
    ap.add_argument("--out", default=DEFAULT_OUT, help=f"folder for schedule.json/.md (default {DEFAULT_OUT})")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    a = ap.parse_args(argv)
    sample = boxmod.BoxSample(n=a.lhs, seed=a.seed, freq=a.freq)
    sample.check()  # bad input exits 2 before anything compiles
    ctrls = a.controllers.split(",") if a.controllers else None
    import jax

    jax.config.update("jax_enable_x64", True)
    out = run(a.map, ctrls, sample, progress=not a.quiet)
    from jaxforce.io import atomic_write_text, ensure_writable_dir, manifest, write_json

    argv_ = ["python -m tuning.tissue.schedule", *(sys.argv[1:] if argv is None else argv)]
    d = ensure_writable_dir(a.out)
    write_json(d / "schedule.json", {**out, "manifest": manifest({"map": a.map, "sample": out["sample"]}, a.seed,
                                                                  argv=argv_)})
    md = markdown(out, argv_)
    atomic_write_text(d / "schedule.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
