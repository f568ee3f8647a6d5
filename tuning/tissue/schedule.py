"""A two-set gain schedule on the tissue's damping ``a_hc``: what switching sets buys over one set.

The oracle map shows each controller's main gain following ``a_hc`` (docs/tissue-box.md): lightly
damped tissue takes the defaults' high gains, damped tissue the robust set's low ones. This measures
the simplest schedule built on that: set ``low`` (default: the shipped defaults) where
``a_hc <= a_switch``, set ``high`` (default: the robust box set) above.

* ``a_switch`` is chosen on one box sample (default: the oracle map's points, 1024, seed 4242) and
  the schedule is measured on another (default: the headline's, 2048, seed 2026), each through
  :func:`tuning.tissue.box.evaluate` for both sets.
* The schedule uses each tissue's true ``a_hc``, which the controller does not measure; a schedule on
  an *estimated* ``a_hc`` would also carry the estimate's errors. It is a measurement, not a gain set
  to ship.
* Its certificate is the frozen one: the linearised loop of the set in use at each sampled membrane
  (:func:`tuning.tissue.stable_share.radii_on`). Each run uses one set throughout, so switching is
  never exercised, and two stable loops switched are not proven stable by that.

Usage::

    python -m tuning.tissue.schedule [--controllers proposed,...] [--low proposed=FILE] [--high proposed=FILE]
        [--choose-lhs 1024 --choose-seed 4242] [--lhs 2048 --seed 2026] [--out tuning/results/tissue_box/schedule]
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from jaxforce import ParameterError
from jaxforce.world import gamma_from_a_hc

from . import box as boxmod
from . import oracle
from .mapping import CONTROLLERS

DEFAULT_OUT = "tuning/results/tissue_box/schedule"
CHOOSE = boxmod.BoxSample(n=1024, seed=4242)
"""Where the switch is chosen: the oracle map's points (``jaxforce map --lhs 1024``, its default seed)."""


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


def default_sets(controllers: Sequence[str]) -> tuple[dict, dict]:
    """``(low, high)``: ``"defaults"`` below the switch and the robust box set (``best_params.json``) above."""
    return ({c: "defaults" for c in controllers},
            {c: str(oracle.robust_params_file(c, "best")) for c in controllers})


def check_sets(controllers: Sequence[str], low: dict, high: dict) -> None:
    """Known controllers, and every set ``"defaults"`` or an existing file (before anything compiles)."""
    for c in controllers:
        if c not in CONTROLLERS:
            raise ParameterError(f"schedule: controller = {c!r}; allowed: {list(CONTROLLERS)}")
    for side, sets in (("low", low), ("high", high)):
        for c, f in sets.items():
            if c not in controllers:
                raise ParameterError(f"schedule: --{side} {c}={f}: {c!r} is not among the controllers "
                                     f"{list(controllers)}")
            if f != "defaults" and not Path(f).is_file():
                raise ParameterError(f"schedule: --{side} {c}={f}: no such file; allowed: a parameter file or "
                                     "'defaults'")


def _passes(sample: boxmod.BoxSample, sets: dict, controllers: Sequence[str], progress: bool) -> dict:
    """``{controller: (a_hc, lam, nu, pass mask)}`` of each controller's set on ``sample``."""
    files = {c: f for c, f in sets.items() if f != "defaults"}
    tab = boxmod.evaluate(sample, files, controllers, progress=progress)
    out = {}
    for c in controllers:
        sel = np.asarray(tab["table"]["controller"]) == c
        col = lambda k: np.asarray(tab["table"][k], float)[sel]
        out[c] = (col("membrane.a_hc"), col("membrane.lam"), col("membrane.nu"), boxmod.pass_mask(tab["table"], c))
    return {"by_controller": out, "command": tab["command"]}


def run(controllers: Sequence[str] = CONTROLLERS, low: dict | None = None, high: dict | None = None,
        choose: boxmod.BoxSample = CHOOSE, sample: boxmod.BoxSample | None = None, progress: bool = False) -> dict:
    """Choose each controller's switch on ``choose`` and measure the schedule on ``sample``.

    Args:
      controllers: which controllers.
      low, high: ``{controller: parameter file or "defaults"}`` below / above the switch (default:
        :func:`default_sets`; a controller missing from one takes that default).

    Returns ``{"choose", "sample", "commands", "controllers": {name: {...}}}`` with, per controller, the
    sets, the switch, the pass rates on ``choose`` (low, high, schedule) and on ``sample`` (low, high,
    schedule), the share of ``sample`` on the low set, and the share where the high set's, and the set in
    use's, linearised loop is unstable (sampled-loop radius above 1 at any of the certificate's forces)."""
    from .stable_share import radii_on

    names = list(controllers)
    d_low, d_high = default_sets([c for c in names if c in CONTROLLERS])  # an unknown name: check_sets says so
    low, high = {**d_low, **(low or {})}, {**d_high, **(high or {})}
    check_sets(names, low, high)
    sample = sample or boxmod.BoxSample()
    choose.check(), sample.check()
    if (choose.n, choose.seed) == (sample.n, sample.seed):
        raise ParameterError(f"schedule: --choose-lhs/--choose-seed = {choose.n}/{choose.seed} is the measured sample "
                             "itself; allowed: another sample (a switch chosen on its own points is measured in-sample)")
    got = {(which, side): _passes(smp, sets, names, progress)
           for which, smp in (("choose", choose), ("sample", sample)) for side, sets in (("low", low), ("high", high))}
    pct = lambda m: float(np.mean(m))
    out = {"choose": {"n": choose.n, "seed": choose.seed}, "sample": {"n": sample.n, "seed": sample.seed,
           "freq": sample.freq, "duration": sample.duration, "world": sample.world},
           "commands": {f"{w}_{s}": g["command"] for (w, s), g in got.items()}, "controllers": {}}
    for c in names:
        a_c, _, _, lo_c = got[("choose", "low")]["by_controller"][c]
        hi_c = got[("choose", "high")]["by_controller"][c][3]
        a_switch, rate_choose = best_switch(a_c, lo_c, hi_c)
        a, lam, nu, lo = got[("sample", "low")]["by_controller"][c]
        hi = got[("sample", "high")]["by_controller"][c][3]
        gamma = gamma_from_a_hc(a, lam)
        as_file = lambda f: "default" if f == "defaults" else f
        r_hi = radii_on(c, as_file(high[c]), lam, gamma, nu)
        radius = schedule_mask(a, radii_on(c, as_file(low[c]), lam, gamma, nu), r_hi, a_switch)
        out["controllers"][c] = {
            "low": low[c], "high": high[c], "a_switch": a_switch,
            "choose": {"low": pct(lo_c), "high": pct(hi_c), "schedule": rate_choose},
            "sample": {"low": pct(lo), "high": pct(hi), "schedule": pct(schedule_mask(a, lo, hi, a_switch)),
                       "share_low": pct(a <= a_switch)},
            "unstable_share": {"high": pct(r_hi > 1.0), "schedule": pct(radius > 1.0)},
        }
    return out


def markdown(out: dict, argv: Sequence[str] = ()) -> str:
    s, ch = out["sample"], out["choose"]
    L = ["# Two-set schedule on the tissue's damping a_hc", "",
         f"Command: `{' '.join(argv)}`" if argv else "", "",
         "Schedule: set `low` where a_hc <= a_switch, set `high` above. a_switch is chosen on one box sample "
         f"({ch['n']}-point LHS, seed {ch['seed']}) and the schedule measured on another ({s['n']}-point LHS, "
         f"seed {s['seed']}), {s['freq']:g} Hz, {s['duration']:g} s, world {s['world']}. It uses each tissue's "
         "true a_hc, which the controller does not measure; a schedule on an estimate would also carry the "
         "estimate's errors. It is a measurement, not a set to ship.", "",
         "| controller | low / high set | a_switch [s/m] | chosen on: low / high / schedule | measured on: low / high / "
         "schedule | share on low | linearised loop unstable: high / schedule |",
         "|---|---|---|---|---|---|---|"]
    pct = lambda v: f"{100 * v:.1f} %"
    for c, r in out["controllers"].items():
        m, p = r["choose"], r["sample"]
        L.append(f"| {c} | {r['low']} / {r['high']} | {r['a_switch']:.1f} | {pct(m['low'])} / {pct(m['high'])} / "
                 f"{pct(m['schedule'])} | {pct(p['low'])} / {pct(p['high'])} / **{pct(p['schedule'])}** | "
                 f"{pct(p['share_low'])} | {pct(r['unstable_share']['high'])} / {pct(r['unstable_share']['schedule'])} |")
    L += [""] + [f"Sweep ({k.replace('_', ', ')}): `{v}`" for k, v in out["commands"].items()]
    return "\n".join(L) + "\n"


def _sets(items: Sequence[str], flag: str) -> dict:
    from jaxforce.io import split_params_spec

    out = {}
    for it in items:
        c, f = split_params_spec(it)
        if not c or not f:
            raise ParameterError(f"schedule: {flag} {it!r}; allowed: CONTROLLER=FILE or CONTROLLER=defaults")
        out[c] = f
    return out


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded

    return guarded("python -m tuning.tissue.schedule", lambda: _main(argv))


def _main(argv) -> int:
    import sys

    from jaxforce.validation import Parser  # usage errors in one line, exit code 2
    ap = Parser(prog="python -m tuning.tissue.schedule", description=__doc__.split("\n\n")[0])
    ap.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated (default: all four)")
    ap.add_argument("--low", action="append", default=[], metavar="CONTROLLER=FILE",
                    help="set below the switch (repeatable; default: defaults)")
    ap.add_argument("--high", action="append", default=[], metavar="CONTROLLER=FILE",
                    help="set above the switch (repeatable; default: the robust box set, best_params.json)")
    ap.add_argument("--choose-lhs", type=int, default=CHOOSE.n, help=f"points of the sample the switch is chosen on "
                    f"(default {CHOOSE.n}: the oracle map's)")
    ap.add_argument("--choose-seed", type=int, default=CHOOSE.seed, help=f"its seed (default {CHOOSE.seed})")
    ap.add_argument("--lhs", type=int, default=2048, help="points of the sample the schedule is measured on (default 2048)")
    ap.add_argument("--seed", type=int, default=2026, help="its sampler and noise seed (default 2026)")
    ap.add_argument("--freq", type=float, default=0.5, help="reference frequency of both samples, Hz (default 0.5)")
    ap.add_argument("--out", default=DEFAULT_OUT, help=f"folder for schedule.json/.md (default {DEFAULT_OUT})")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    a = ap.parse_args(argv)
    names = [c for c in a.controllers.split(",") if c]
    low, high = _sets(a.low, "--low"), _sets(a.high, "--high")
    choose = boxmod.BoxSample(n=a.choose_lhs, seed=a.choose_seed, freq=a.freq)
    sample = boxmod.BoxSample(n=a.lhs, seed=a.seed, freq=a.freq)
    # run() checks every input (controllers, sets, both samples) before anything compiles: bad input exits 2
    import jax

    jax.config.update("jax_enable_x64", True)
    out = run(names, low, high, choose, sample, progress=not a.quiet)
    from jaxforce.io import atomic_write_text, ensure_writable_dir, manifest, write_json

    argv_ = ["python -m tuning.tissue.schedule", *(sys.argv[1:] if argv is None else argv)]
    d = ensure_writable_dir(a.out)
    write_json(d / "schedule.json", {**out, "manifest": manifest({"sets": {"low": low, "high": high},
                                                                  "choose": out["choose"], "sample": out["sample"]},
                                                                 a.seed, argv=argv_)})
    md = markdown(out, argv_)
    atomic_write_text(d / "schedule.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
