"""The box pass rates (issue 16, headline): shipped defaults and robust box sets of every controller on a
2048-point LHS of the tissue box, at 0.5 Hz and 1 Hz; ``summary.json`` and ``summary.md``."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Sequence

from jaxforce.rundir import check_same_study
from jaxforce.validation import ParameterError

from ..shipped import locate
from . import box as boxmod
from .oracle import RESULTS, robust_params_file

CONTROLLERS = ("proposed", "wo_smc", "pid_dob", "mfitsmc")
TARGET = 0.90  # box pass rate of the robust proposed set
TARGET_OF_ORACLE = 0.95  # ... or this share of the oracle's pass rate, where the map shows 90 % is out of reach


def robust_files(controllers: Sequence[str], which: str = "best") -> dict[str, str]:
    """``{controller: file}`` of one set of every box tuning run (see :data:`tuning.tissue.oracle.ROBUST_FILES`)."""
    from jaxforce import ParameterError

    missing = [c for c in controllers if not robust_params_file(c, which).exists()]
    if missing:
        raise ParameterError(f"box summary: no robust set for {missing}; allowed: controllers with "
                             f"{RESULTS}/<controller>/best_params.json (run jaxforce tune --config "
                             "tuning/configs/tissue_box_<controller>.toml first)")
    return {c: str(robust_params_file(c, which)) for c in controllers}


def start_files(controllers: Sequence[str]) -> dict[str, str]:
    """``{controller: file}`` of the box configs' warm starts (``start_params``), where a config has one."""
    from tuning.config import load

    from .oracle import CONFIGS

    out = {}
    for c in controllers:
        path = locate(CONFIGS / f"tissue_box_{c}.toml")
        start = load(path).start_params if path.exists() else ""
        if start:
            out[c] = str(start)
    return out


NOMINAL = Path("tuning/results/nominal")
"""The nominal-world sets of the fair comparison (``tuning/configs/nominal_<controller>.toml``)."""


def nominal_files(controllers: Sequence[str]) -> dict[str, str]:
    """``{controller: file}`` of the nominal-world tuned sets, where every controller has one (else empty)."""
    files = {c: locate(NOMINAL / c / "best_params.json") for c in controllers}
    return {c: str(f) for c, f in files.items()} if all(f.exists() for f in files.values()) else {}


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (95 % for ``z = 1.96``) of a pass fraction ``k / n``: how far the box's pass
    rate may lie from a sample's. For an LHS sample (stratified, not independent draws) it is conservative."""
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"k = {k}, n = {n}; allowed: 0 <= k <= n, n >= 1")
    p, zz = k / n, z * z
    mid, half = (p + zz / (2 * n)) / (1 + zz / n), z * math.sqrt(p * (1 - p) / n + zz / (4 * n * n)) / (1 + zz / n)
    return max(0.0, mid - half), min(1.0, mid + half)


def _interval(r: dict) -> str:
    """`` [lo, hi]`` (per cent) of a controller's result, or nothing for results written without the counts."""
    if "n_pass" not in r or not r.get("n_points"):
        return ""
    lo, hi = wilson_interval(r["n_pass"], r["n_points"])
    return f" [{100 * lo:.1f}, {100 * hi:.1f}]"


def pass_rates(s: dict) -> dict[str, dict[str, float]]:
    """``{controller: {"<set> <freq>": fraction}}`` of a :func:`box_summary` (the shape the fair
    comparison reads, :func:`experiments.tuned.load_summary`)."""
    out: dict[str, dict[str, float]] = {}
    for key, sets in s["results"].items():
        for set_name, ev in sets.items():
            for c, r in ev["controllers"].items():
                out.setdefault(c, {})[f"{set_name} {key.replace('Hz', ' Hz')}"] = r["pass_rate"]
    return out


def box_summary(sample: boxmod.BoxSample, freqs: Sequence[float] = (0.5, 1.0),
                controllers: Sequence[str] = CONTROLLERS, progress: bool = False, sweeps_dir=None,
                params: dict[str, str] | None = None) -> dict:
    """Evaluate the defaults, the box configs' warm starts (where every controller has one), the robust
    sets (``best_params.json``: recommended, certified) and the CMA-ES baseline's sets of ``controllers``
    on ``sample`` at each of ``freqs``.

    ``sweeps_dir``: keep each sweep's chunks and tables in ``sweeps_dir/<freq>_<set>/`` (a rerun reuses
    the chunks of every controller and set already computed). ``params``: ``{controller: parameter file}``
    of a set of the user's, evaluated alike as the set ``params`` (its controllers only)."""
    check_study(sample, freqs, controllers, params)
    sets = {"default": {}, "start": start_files(controllers), "robust": robust_files(controllers),
            "cmaes": robust_files(controllers, "cmaes")}
    if len(sets["start"]) < len(controllers):
        sets.pop("start")
    nominal = nominal_files(controllers)
    if nominal:
        sets["nominal"] = nominal
    if params:
        sets["params"] = dict(params)
    out = {"criterion": f"status ok, gains not failing Property 1, and MaxAE <= {boxmod.PASS_THRESHOLD * 1e3:g} mN",
           "sample": dataclasses.asdict(sample), "box": boxmod.tissue_box(), "results": {}}
    for f in freqs:
        s = dataclasses.replace(sample, freq=float(f))
        key = f"{f:g}Hz"
        out["results"][key] = {}
        for set_name, files in sets.items():
            sub = None if sweeps_dir is None else Path(sweeps_dir) / f"{key}_{set_name}"
            ev = boxmod.evaluate(s, files, list(files) if set_name == "params" else controllers, out_dir=sub,
                                 progress=progress)
            ev.pop("table")
            out["results"][key][set_name] = ev
    return out


def oracle_ratio(map_dir: Path) -> dict | None:
    """Robust / oracle pass rate per controller from the oracle maps over an LHS of the box found in
    ``map_dir`` (``map.json``, or one ``<controller>/map.json`` per controller); None if there is none."""
    out = {}
    for f in sorted([map_dir / "map.json", *map_dir.glob("*/map.json")]):
        if not f.exists():
            continue
        m = json.loads(f.read_text())
        if m["design"]["kind"] != "lhs":
            continue
        for c, r in m["controllers"].items():
            out[c] = dict(r["pass_rate"], n_points=len(r["oracle"]), robust_set=m.get("robust_set", "best"),
                          file=str(f))
    return out or None


def _rows(sets: dict):
    """``(controller, set name, result)`` of one frequency's sets, by controller, then set; a ``--params``
    set covers its own controllers only."""
    for c in sets["robust"]["controllers"]:
        for set_name, ev in sets.items():
            if c in ev["controllers"]:
                yield c, set_name, ev["controllers"][c]


def _band_table(sets: dict) -> list[str]:
    """Markdown lines: each set's pass rate per damping band (``by_a_hc``), where in the box it fails;
    none for results written before the bands were recorded."""
    rows = [(c, n, r["by_a_hc"]) for c, n, r in _rows(sets) if r.get("by_a_hc")]
    if not rows:
        return []
    bands = [f"{b['a_hc'][0]:g}-{b['a_hc'][1]:g}" for b in rows[0][2]]
    rate = lambda b: "-" if not b["n"] else f"{100 * b['pass_rate']:.0f} %"
    return (["", "Pass rate by damping band (`a_hc`, s/m; each band's point count is in `summary.json`, `by_a_hc`):", "",
             "| controller | set | " + " | ".join(bands) + " |", "|---|---|" + "---|" * len(bands)]
            + [f"| {c} | {n} | " + " | ".join(rate(b) for b in bs) + " |" for c, n, bs in rows])


def to_markdown(s: dict, argv: Sequence[str] = (), oracle: dict | None = None) -> str:
    from jaxforce.simulate import STATUS_NAMES

    smp = s["sample"]
    pre = f", preload {1e3 * smp['offset']:g} mN" if smp.get("offset") else ""
    lines = [f"# Tissue-box pass rates ({smp['n']}-point LHS, seed {smp['seed']}, {smp['duration']:g} s, "
             f"world {smp['world']}{pre})", "", f"Criterion: {s['criterion']}.", "",
             "Sets: `default` the shipped defaults; `start` the box config's warm start (`start_params`); "
             "`robust` its run's `best_params.json` (the certified recommendation); `cmaes` its "
             "`baseline_params.json` (pycma); `nominal` the nominal-world tuned sets "
             f"(`{NOMINAL}/<controller>/best_params.json`), where they exist; `params` the files given "
             "with `--params`.", ""]
    if argv:
        lines += [f"Produced by: `{' '.join(argv)}`", ""]
    names = list(STATUS_NAMES.values())
    for key, sets in s["results"].items():
        lines += [f"## {key}", "", "| controller | set | pass rate | MaxAE p50 / p90 [mN] | "
                  + " | ".join(names) + " |", "|---|---|---|---|" + "---|" * len(names)]
        for c, set_name, r in _rows(sets):
            q = r["maxae_mN_quantiles_of_ok"]
            lines.append(f"| {c} | {set_name} | {100 * r['pass_rate']:.1f} % | {q['p50']:.1f} / {q['p90']:.1f} | "
                         + " | ".join(str(r["status"].get(n, 0)) for n in names) + " |")
        lines += ["", "Failing runs by where in the reference's period their MaxAE falls (quarters from a trough, "
                  "`F_d = F_pre`; the peak at half the period):", "",
                  "| controller | set | failing runs | " + " | ".join(boxmod.PHASES) + " |",
                  "|---|---|---|" + "---|" * len(boxmod.PHASES)]
        for c, set_name, r in _rows(sets):
            ph = r["failures_by_phase"]
            lines.append(f"| {c} | {set_name} | {r['n_points'] - r['n_pass']} | "
                         + " | ".join(str(ph[n]) for n in boxmod.PHASES) + " |")
        lines += _band_table(sets)
        lines += [""] + [f"- {n}: `{sets[n]['command']}`" for n in sets] + [""]
    lines += ["## Targets", "", "In brackets: the 95 % Wilson interval of the box's pass rate given the sample's "
              "points (conservative for an LHS).", ""]
    hz = s["results"].get("0.5Hz")
    for c in (hz or {}).get("robust", {}).get("controllers", {}):
        r = hz["robust"]["controllers"][c]
        rate = r["pass_rate"]
        cm = hz["cmaes"]["controllers"][c]["pass_rate"]
        verdict = ("not judged: the target is set on the paper's reference, preload 0" if smp.get("offset")
                   else ("met" if rate >= TARGET else "NOT met"))
        txt = (f"- {c}: box pass rate of the robust set {100 * rate:.1f} %{_interval(r)} (target "
               f"{100 * TARGET:.0f} %: {verdict}); CMA-ES set {100 * cm:.1f} %")
        if oracle and c in oracle and not smp.get("offset"):  # the map is of the paper's reference
            o = oracle[c]
            share = o["robust"] / o["oracle"] if o["oracle"] > 0 else math.nan
            txt += (f"; on the oracle map ({o['n_points']} LHS points, robust set = {o['robust_set']}) "
                    f"robust {100 * o['robust']:.1f} % vs oracle {100 * o['oracle']:.1f} % = {100 * share:.0f} % "
                    "of the oracle; ")
            if o["oracle"] >= TARGET:
                txt += (f"the oracle reaches {100 * TARGET:.0f} %, so the {100 * TARGET_OF_ORACLE:.0f} %-of-oracle "
                        "clause does not apply")
            else:
                txt += (f"the oracle stays below {100 * TARGET:.0f} %, so the {100 * TARGET_OF_ORACLE:.0f} %-of-oracle "
                        f"clause applies to the map's set: {'met' if share >= TARGET_OF_ORACLE else 'NOT met'}")
        lines.append(txt)
    return "\n".join(lines) + "\n"


def check_study(sample: boxmod.BoxSample, freqs: Sequence[float], controllers: Sequence[str],
                params: dict[str, str] | None = None) -> None:
    """The sample at every frequency, the controller names and the ``--params`` files, before anything is
    simulated or written.

    Raises:
      ParameterError: a field out of range (naming it, the value and the range), an unknown controller, a
        ``--params`` file of a controller not evaluated, or a file that does not load.
    """
    import jaxforce
    from jaxforce.io import load_params

    for f in freqs:
        dataclasses.replace(sample, freq=float(f)).check()
    for c in controllers:
        jaxforce.controller(c)
    for c, path in (params or {}).items():
        if c not in controllers:
            raise ParameterError(f"--params {path}: its controller {c!r} is not evaluated; allowed: a file of "
                                 f"one of {list(controllers)} (add --controller {c})")
        load_params(path)


def identity(sample: boxmod.BoxSample, freqs: Sequence[float], controllers: Sequence[str],
             params: dict[str, str] | None = None) -> dict:
    """What makes two box summaries the same study: the sample (less its frequency), the frequencies, the
    controllers and the ``--params`` files; compared by :func:`check_out` against the summary already in a
    folder."""
    smp = {k: v for k, v in dataclasses.asdict(sample).items() if k != "freq"}
    return {"sample": json.loads(json.dumps(smp)), "freqs": [f"{float(f):g}Hz" for f in freqs],
            "controllers": list(controllers), "params": {c: str(p) for c, p in (params or {}).items()}}


def _identity_of(doc: dict) -> dict:
    """:func:`identity` of a written summary (a field it predates takes the sample's default)."""
    sets = next(iter(doc["results"].values()))
    sample = boxmod.BoxSample(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in doc["sample"].items()})
    given = {c: r["params"] for c, r in sets.get("params", {}).get("controllers", {}).items()}
    return identity(sample, [float(k.removesuffix("Hz")) for k in doc["results"]],
                    list(next(iter(sets.values()))["controllers"]), given)


def check_out(out_dir: str | Path, ident: dict, force: bool = False) -> Path:
    """Before any simulation: ``out_dir`` must be writable, and a ``summary.json`` already there must be
    of the same study (:func:`identity`) unless ``force``; a rerun of the same study replaces it.

    Raises:
      ParameterError: an unwritable folder, or another study's (or an unreadable) summary without ``force``.
    """
    from jaxforce.io import ensure_writable_dir

    out = ensure_writable_dir(out_dir)
    f = out / "summary.json"
    if force or not f.exists():
        return out
    check_same_study(f, _identity_of, ident, "box summary")
    return out


def write(s: dict, out_dir: str | Path = RESULTS, argv: Sequence[str] = ()) -> list[Path]:
    from jaxforce.io import atomic_write_text, ensure_writable_dir, manifest, write_json

    out = ensure_writable_dir(out_dir)
    oracle = oracle_ratio(out / "map")
    doc = dict(s, pass_rate=pass_rates(s), command=" ".join(argv), oracle_map=oracle,
               manifest=manifest({"sample": s["sample"], "box": s["box"]}, s["sample"]["seed"], argv=list(argv)))
    write_json(out / "summary.json", doc)
    atomic_write_text(out / "summary.md", to_markdown(s, argv, oracle))
    return [out / "summary.json", out / "summary.md"]
