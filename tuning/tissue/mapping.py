"""The oracle map (``jaxforce map``): per tissue point, the best error of a gain set tuned for that point,
beside the robust box set's and the shipped defaults' errors on the same runs.

The design is a sweep design (:func:`jaxforce.plan_sweep`): a grid over ``lam`` (log) x ``a_hc`` at one
``nu``, or an LHS of the whole box. The robust and default sets are evaluated with
:func:`jaxforce.run_sweep` on that design; the oracle with :func:`tuning.tissue.oracle.tune_points`.
Where the oracle passes and the robust set does not, one gain set is not enough there (gain
scheduling over the tissue would be needed); where neither passes, no tuning of that controller's
parameters found a passing point within the budget. ``map.json`` keeps each point's oracle gains, and
``map.md`` relates them to the tissue (:func:`gains_table_md`), which is what a schedule would follow.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import time
from pathlib import Path
from typing import Sequence

import numpy as np

import jaxforce
from jaxforce import ParameterError

from . import box as boxmod
from . import oracle, summary

CONTROLLERS = ("proposed", "wo_smc", "pid_dob", "mfitsmc")


@dataclasses.dataclass(frozen=True)
class MapDesign:
    """The points of the map.

    Attributes:
      kind: ``grid`` (``n_lam x n_a_hc`` points at ``nu``) or ``lhs`` (``n`` points over the box).
      n_lam, n_a_hc, nu: grid size and exponent.
      n: LHS points.
      seed: sampler seed and evaluation noise seed (the oracle trains on ``seed + 1``).
      freq, duration, world: the evaluation run (the box criterion's: 0.5 Hz, 5 s, default world).
    """

    kind: str = "grid"
    n_lam: int = 8
    n_a_hc: int = 8
    nu: float = 1.5
    n: int = 64
    seed: int = 4242
    freq: float = 0.5
    duration: float = 5.0
    world: str = "default"

    @property
    def n_points(self) -> int:
        return self.n_lam * self.n_a_hc if self.kind == "grid" else self.n

    def sample(self) -> boxmod.BoxSample:
        return boxmod.BoxSample(n=max(self.n, 1), seed=self.seed, freq=self.freq, duration=self.duration,
                                world=self.world)

    def sweep_config(self, controllers: Sequence[str], params_files: dict[str, str]) -> jaxforce.SweepConfig:
        if self.kind not in ("grid", "lhs"):
            raise ParameterError(f"tissue map: kind = {self.kind!r}; allowed: ['grid', 'lhs']")
        if self.kind == "lhs":
            return boxmod.sweep_config(self.sample(), controllers, params_files)
        box = boxmod.tissue_box()
        for name, v in (("n_lam", self.n_lam), ("n_a_hc", self.n_a_hc)):
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 4096:
                raise ParameterError(f"tissue map: {name} = {v!r}; allowed: an integer in [1, 4096]")
        lo, hi, _ = box["membrane.nu"]
        if isinstance(self.nu, bool) or not isinstance(self.nu, (int, float)) or not lo <= self.nu <= hi:
            raise ParameterError(f"tissue map: nu = {self.nu!r}; allowed: a number in [{lo:g}, {hi:g}]")
        self.sample().check()  # seed, freq, duration, world
        (llo, lhi, _), (alo, ahi, _) = box["membrane.lam"], box["membrane.a_hc"]
        grid = (jaxforce.Axis.linspace("membrane.lam", llo, lhi, self.n_lam, log=True),
                jaxforce.Axis.linspace("membrane.a_hc", alo, ahi, self.n_a_hc),
                jaxforce.Axis("membrane.nu", (float(self.nu),)))
        return jaxforce.SweepConfig(controllers=tuple(controllers), params_files=tuple(params_files.items()),
                                    world=self.world, freq=float(self.freq), duration=float(self.duration),
                                    grid=grid, seed=int(self.seed), threshold=boxmod.PASS_THRESHOLD,
                                    heatmap=("membrane.lam", "membrane.a_hc"))


def _maxae_of(table: dict, controller: str) -> np.ndarray:
    from jaxforce.simulate import OK

    sel = np.asarray(table["controller"]) == controller
    m = np.asarray(table["maxae"], dtype=float)[sel]
    return np.where(np.asarray(table["status_code"])[sel] == OK, m, np.inf)


@dataclasses.dataclass(frozen=True)
class MapPlan:
    """What :func:`check_map` found: the robust set files, the two sweeps and the design's membranes."""

    robust: dict
    cfg_robust: jaxforce.SweepConfig
    cfg_default: jaxforce.SweepConfig
    columns: dict
    membranes: np.ndarray


def check_map(design: MapDesign, controllers: Sequence[str] = CONTROLLERS, *, budget: int = 12,
              robust_set: str = "best", memory_limit: float | None = None, too_large: str = "shrink") -> MapPlan:
    """Every check of :func:`run_map` (controllers, design, sizes, memory), before anything compiles.

    Raises:
      ParameterError: bad input, named.
    """
    for c in controllers:
        if c not in CONTROLLERS:
            raise ParameterError(f"tissue map: controller = {c!r}; allowed: {list(CONTROLLERS)}")
    robust = {c: str(oracle.robust_params_file(c, robust_set)) for c in controllers
              if oracle.robust_params_file(c, robust_set).exists()}
    cfg_r = design.sweep_config(controllers, robust)
    cfg_d = design.sweep_config(controllers, {})
    p = jaxforce.plan_sweep(cfg_r)
    names, values = p.design.names, p.design.values
    mem = oracle.membranes_of_design(names, values, design.nu)
    from jaxforce.sweep import available_memory

    limit = available_memory() if memory_limit is None else float(memory_limit)
    for c in controllers:
        cfg = oracle.map_config(c, iterations=budget, freq=design.freq, duration=design.duration,
                                world=design.world, train_seed=design.seed + 1, start=robust_set)
        oracle.plan_chunks(len(mem), oracle.bytes_per_problem(cfg), limit, too_large)
    return MapPlan(robust, cfg_r, cfg_d, {n: values[:, j].tolist() for j, n in enumerate(names)}, mem)


def run_map(design: MapDesign, controllers: Sequence[str] = CONTROLLERS, *, budget: int = 12,
            robust_set: str = "best", memory_limit: float | None = None, too_large: str = "shrink",
            progress: bool = False, folder: "MapFolder | None" = None, plan: MapPlan | None = None) -> dict:
    """The oracle map of ``controllers`` over ``design``.

    With a ``folder`` (:func:`open_folder`), the sweeps and each controller's result are written there
    as they finish, and those an earlier, interrupted run of the same study finished are reused.
    ``plan``: what :func:`check_map` returned for these arguments, when the caller checked them already.

    Returns:
      a dict: ``design`` (column arrays, units in the names), per controller ``oracle``, ``robust``,
      ``default`` MaxAE arrays in N (``inf``: the run was not ok), ``start`` (the oracle's start on
      its evaluation run), pass rates, wall times, notes.
    """
    plan = plan or check_map(design, controllers, budget=budget, robust_set=robust_set, memory_limit=memory_limit,
                             too_large=too_large)
    folder = folder or MapFolder(None)
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    sweeps = folder.result("sweeps", _inputs(plan.robust.values()), lambda: _sweeps(plan, controllers, progress))
    out = {"design": {**dataclasses.asdict(design), "columns": plan.columns},
           "budget_iterations": budget, "controllers": {}, "notes": [], "sweep_s": sweeps["sweep_s"],
           "robust_params": plan.robust, "robust_set": robust_set,
           "commands": {"robust": _sweep_command(design, controllers, plan.robust),
                        "default": _sweep_command(design, controllers, {})}}
    for c in controllers:
        also = _other_sets(c, robust_set)
        files = ([plan.robust[c]] if c in plan.robust else []) + also
        tune = functools.partial(_tune_controller, c, plan, design, budget, robust_set, also, sweeps, memory_limit,
                                 too_large, progress)
        r = folder.result(f"controller-{c}", {"controller": c, **_inputs(files)}, tune)
        out["notes"] += r.pop("notes")
        out["controllers"][c] = r
    if folder.reused:
        out["notes"].append(f"resumed: {', '.join(folder.reused)} reused from an earlier run of this study in the "
                            "folder; wall_s counts this invocation only")
    out.update(wall_s=time.perf_counter() - t0, cores=os.cpu_count(), loadavg_start=load0)
    return out


def _sweeps(plan: MapPlan, controllers: Sequence[str], progress: bool) -> dict:
    """The robust and default sets' MaxAE per controller and point (the two sweeps), and their wall time."""
    t0 = time.perf_counter()
    r_rob = jaxforce.run_sweep(plan.cfg_robust, None, progress=progress)
    r_def = jaxforce.run_sweep(plan.cfg_default, None, progress=progress)
    return {"robust": {c: _maxae_of(r_rob.table, c).tolist() for c in controllers},
            "default": {c: _maxae_of(r_def.table, c).tolist() for c in controllers},
            "sweep_s": time.perf_counter() - t0}


def _other_sets(controller: str, robust_set: str) -> list[str]:
    """Every other set a user has for ``controller``: the box run's other files, the box config's warm
    start and the defaults (one forward run per point each)."""
    also = [str(oracle.robust_params_file(controller, w)) for w in oracle.ROBUST_FILES
            if w != robust_set and oracle.robust_params_file(controller, w).exists()]
    return also + [f for f in summary.start_files([controller]).values() if Path(f).exists()] + ["defaults"]


def _tune_controller(c: str, plan: MapPlan, design: MapDesign, budget: int, robust_set: str, also: list[str],
                     sweeps: dict, memory_limit, too_large: str, progress: bool) -> dict:
    """One controller's entry of the map (its oracle tuned per point; the sweeps' MaxAE beside it)."""
    t1 = time.perf_counter()
    pr = oracle.tune_points(c, plan.membranes, budget, design.seed, freq=design.freq, duration=design.duration,
                            world=design.world, start=robust_set, also=also, memory_limit=memory_limit,
                            too_large=too_large, progress=progress)
    rob, dft, orc = np.asarray(sweeps["robust"][c], float), np.asarray(sweeps["default"][c], float), pr.maxae
    return {"oracle": orc.tolist(), "robust": rob.tolist(), "default": dft.tolist(),
            "start": pr.start_maxae.tolist(), "train_tuned_mN": pr.train_tuned.tolist(),
            "train_start_mN": pr.train_start.tolist(),
            "gains": {k: v.tolist() for k, v in pr.gains.items()},
            "robust_set": plan.robust.get(c, "defaults (no robust set found)"),
            "pass_rate": {"oracle": oracle.pass_rate(orc), "robust": oracle.pass_rate(rob),
                          "default": oracle.pass_rate(dft)},
            "tune_s": time.perf_counter() - t1, "notes": list(pr.notes)}


def _inputs(files) -> dict:
    """The parameter files a part reads, each with a hash of its content (a retuned set is not reused)."""
    import hashlib

    return {"inputs": {str(f): hashlib.sha256(Path(f).read_bytes()).hexdigest()[:16]
                       for f in files if f != "defaults"}}


def study(design: MapDesign, controllers: Sequence[str], budget: int, robust_set: str) -> dict:
    """What makes two maps the same study (the run folder's config, :mod:`jaxforce.rundir`): the design,
    the budget, the controllers and the robust set. Memory and chunking options are not in it (a point's
    result does not depend on its batch)."""
    d = dataclasses.asdict(design)
    d.update(nu=float(design.nu), freq=float(design.freq), duration=float(design.duration))
    return {"design": d, "budget": int(budget), "controllers": list(controllers), "robust_set": robust_set}


def _study_of_map(doc: dict) -> dict:
    """:func:`study` of a written ``map.json``."""
    d = doc["design"]
    design = MapDesign(**{f.name: d[f.name] for f in dataclasses.fields(MapDesign)})
    return study(design, list(doc["controllers"]), doc["budget_iterations"], doc.get("robust_set", "best"))


def open_folder(out_dir: str | Path, config: dict, *, force: bool = False) -> "MapFolder":
    """The run folder of a map (:func:`jaxforce.rundir.prepare`, command ``map``), before anything compiles.

    A folder of the same study (``config``, :func:`study`) continues: the parts an interrupted run
    finished are reused. Another study's folder is refused unless ``force``; a ``map.json`` without
    ``run.json`` (written by an older version) counts as its own study's.
    """
    from jaxforce import rundir

    out = Path(out_dir)
    if not force and out.is_dir() and rundir.read_record(out) is None and (out / "map.json").is_file():
        rundir.check_same_study(out / "map.json", _study_of_map, config, "map")
        force = True  # the same study: its files are rewritten
    return MapFolder(rundir.prepare(out, config, command="map", force=force, resume="auto"))


class MapFolder:
    """A map's run folder: each finished part (the sweeps, one controller) is a file in ``parts/``,
    recorded in ``run.json`` as it finishes, so that an interrupted run resumes after it. ``MapFolder(None)``
    keeps nothing."""

    def __init__(self, rd):
        self.rd, self.reused = rd, []

    @property
    def path(self) -> Path:
        return self.rd.path

    def result(self, name: str, inputs: dict, compute) -> dict:
        """Part ``name``: read back when an earlier run finished it from the same ``inputs``, else ``compute()``d
        and recorded."""
        import json

        from jaxforce.io import write_json
        from jaxforce.rundir import fingerprint

        if self.rd is None:
            return compute()
        fp, rel = fingerprint(inputs), f"parts/{name}.json"
        if self.rd.part_ok(name, fp):
            try:
                value = json.loads((self.rd.path / rel).read_text())
                self.reused.append(name)
                return value
            except (OSError, ValueError):
                pass  # an unreadable part is computed again
        value = compute()
        (self.rd.path / "parts").mkdir(exist_ok=True)
        write_json(self.rd.path / rel, value)
        self.rd = self.rd.mark_part(name, fp, [rel])
        return value

    def record(self, name: str, files: Sequence[Path]) -> None:
        """Record files written outside :meth:`result` (the map itself), so that a ``--force`` removes them."""
        if self.rd is not None:
            self.rd = self.rd.mark_part(name, self.rd.fingerprint, files)


def _sweep_command(design: MapDesign, controllers, params_files) -> str:
    if design.kind == "lhs":
        return design.sample().command(controllers, params_files)
    b = boxmod.tissue_box()
    (llo, lhi, _), (alo, ahi, _) = b["membrane.lam"], b["membrane.a_hc"]
    ctl = " ".join(f"--controller {c}" for c in controllers)
    prm = " ".join(f"--params {c}={f}" for c, f in params_files.items())
    return (f"jaxforce sweep --grid membrane.lam={llo:g}:{lhi:g}:{design.n_lam}:log "
            f"--grid membrane.a_hc={alo:g}:{ahi:g}:{design.n_a_hc} --grid membrane.nu={design.nu:g} "
            f"--duration {design.duration:g} --freq {design.freq:g} --world {design.world} --seed {design.seed} "
            f"{ctl} {prm}").strip()


def pass_table_md(res: dict) -> str:
    """The pass-rate table (oracle vs robust vs default) as markdown."""
    rows = ["| controller | default | robust set | oracle (per-point tuning) | robust / oracle |",
            "|---|---|---|---|---|"]
    for c, r in res["controllers"].items():
        pr = r["pass_rate"]
        ratio = pr["robust"] / pr["oracle"] if pr["oracle"] > 0 else math.nan
        rows.append(f"| {c} | {100 * pr['default']:.1f} % | {100 * pr['robust']:.1f} % | {100 * pr['oracle']:.1f} % "
                    f"| {100 * ratio:.0f} % |")
    return "\n".join(rows)


STIFFNESS_FORCE = 0.1
"""N: the force at which :func:`contact_stiffness_of` gives each point's contact stiffness (mid reference)."""


def contact_stiffness_of(res: dict) -> np.ndarray:
    """Each design point's contact stiffness ``dF/dx`` at ``STIFFNESS_FORCE``, N/m (eq. 3, at rest)."""
    from jaxforce.world.contact import Membrane, contact_stiffness, indentation_for_force

    d = res["design"]
    names = list(d["columns"])
    mem = oracle.membranes_of_design(names, np.array([d["columns"][n] for n in names]).T, d["nu"])
    m = Membrane(lam=mem[:, 0], gamma=mem[:, 1], nu=mem[:, 2])
    return np.asarray(contact_stiffness(indentation_for_force(np.full(len(mem), STIFFNESS_FORCE), m), m), float)


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks ``0 .. N-1`` of ``x``, tied values sharing their mean rank."""
    r = np.empty(len(x))
    r[np.argsort(x, kind="stable")] = np.arange(len(x))
    _, inv = np.unique(x, return_inverse=True)
    return (np.bincount(inv, weights=r) / np.bincount(inv))[inv]


def _rank_correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation (ties share their mean rank, as points that kept the same set do);
    NaN when either side is constant."""
    ra, rb = _ranks(np.asarray(a, float)), _ranks(np.asarray(b, float))
    return float(np.corrcoef(ra, rb)[0, 1]) if np.std(ra) > 0 and np.std(rb) > 0 else math.nan


def gains_table_md(res: dict) -> str:
    """Per controller, how the oracle's gains follow the tissue: the median of each tuned scalar in the least,
    middle and most damped third of the points (``a_hc``), and its rank correlation with each tissue column
    of the design that varies and with the contact stiffness (:func:`contact_stiffness_of`). Empty when
    ``map.json`` holds no gains (maps written before they were kept)."""
    with_gains = {c: r for c, r in res["controllers"].items() if r.get("gains")}
    if not with_gains:
        return ""
    cols = {n: np.asarray(v, float) for n, v in res["design"]["columns"].items() if np.ptp(np.asarray(v, float)) > 0}
    cols[f"k at {STIFFNESS_FORCE:g} N"] = contact_stiffness_of(res)
    a = np.asarray(res["design"]["columns"]["membrane.a_hc"], float)
    lo, hi = np.quantile(a, [1 / 3, 2 / 3])
    thirds = (a <= lo, (a > lo) & (a <= hi), a > hi)
    short = lambda n: n.removeprefix("membrane.")
    rows = [f"Oracle gains against the tissue: median per third of the points by damping `a_hc` (<= {lo:.3g}, up to "
            f"{hi:.3g}, above, s/m) and rank correlation over all points with each tissue column and with the "
            f"contact stiffness `k = dF/dx` at {STIFFNESS_FORCE:g} N, N/m (eq. 3). A gain schedule would follow "
            "the column with the strongest correlation.", "",
            "| controller | gain | low a_hc | middle | high a_hc | " + " | ".join(f"corr. {short(n)}" for n in cols) + " |",
            "|---|---|---|---|---|" + "---|" * len(cols)]
    for c, r in with_gains.items():
        for path, vals in r["gains"].items():
            v = np.asarray(vals, float)
            med = " | ".join(f"{np.median(v[t]):.4g}" if t.any() else "-" for t in thirds)  # "-": no point there
            cor = " | ".join(f"{_rank_correlation(v, x):+.2f}" for x in cols.values())
            rows.append(f"| {c} | `{path}` | {med} | {cor} |")
    return "\n".join(rows)


def markdown(res: dict, argv: Sequence[str] = ()) -> str:
    """``map.md``: the design, the pass-rate table, the oracle's gains against the tissue, timings and commands."""
    d = res["design"]
    n = len(next(iter(d["columns"].values())))
    timing = "; ".join(f"{c}: {r['tune_s']:.0f} s" for c, r in res["controllers"].items())
    md = [f"# Oracle map ({d['kind']}, {n} points, {d['freq']:g} Hz, {d['duration']:g} s, world {d['world']})", "",
          f"Robust set: `{res.get('robust_set', 'best')}` of each controller's box tuning run "
          f"({', '.join(f'{c}: {f}' for c, f in res['robust_params'].items())}).", "",
          f"Command: `{' '.join(argv)}`" if argv else "", "",
          "Pass: MaxAE <= 20 mN (status ok). Oracle: each point's own gains: "
          f"{res['budget_iterations']} batched gradient iterations per point from the robust set, and the best "
          "on the point's training run (another noise seed) of that tuned point, the robust set, the robust run's "
          "gradient and CMA-ES points, the box config's warm start and the defaults; scored on the evaluation "
          "run.", "",
          pass_table_md(res), "",
          gains_table_md(res), "",
          f"Sweeps (robust and default sets): {res['sweep_s']:.0f} s. Oracle tuning wall time: {timing}. "
          + (f"Whole map: {res['wall_s']:.0f} s on {res['cores']} cores (load average {res['loadavg_start']:.1f} "
             "at the start), compiles included." if res.get("wall_s") is not None and res.get("loadavg_start") is not None
             else ""), "",
          f"Robust-set sweep: `{res['commands']['robust']}`", "", f"Default sweep: `{res['commands']['default']}`"]
    md += [f"- note: {x}" for x in res["notes"]]
    return "\n".join(md) + "\n"


def write(res: dict, out_dir: str | Path, argv: Sequence[str] = (), folder: MapFolder | None = None) -> list[Path]:
    """``map.json``, ``map.md`` and ``map.png`` (heatmaps) in ``out_dir`` (recorded in ``folder``'s ``run.json``)."""
    from jaxforce.io import atomic_write_text, ensure_writable_dir, manifest, write_json

    from .plots import plot_map

    out = ensure_writable_dir(out_dir)
    res = dict(res, manifest=manifest({"design": res["design"], "budget": res["budget_iterations"]},
                                      res["design"]["seed"], argv=list(argv)))
    write_json(out / "map.json", res)
    png = plot_map(res, out / "map.png")
    atomic_write_text(out / "map.md", markdown(res, argv))
    files = [out / "map.json", out / "map.md", png]
    if folder is not None:
        folder.record("map", files)
    return files


MAP_KEYS = (("design", "kind"), ("design", "n_lam"), ("design", "n_a_hc"), ("design", "nu"), ("design", "seed"),
            ("design", "freq"), ("design", "duration"), ("design", "world"),
            ("design", "columns", "membrane.lam"), ("design", "columns", "membrane.a_hc"),
            ("budget_iterations",), ("controllers",), ("notes",), ("sweep_s",), ("robust_params",),
            ("commands", "robust"), ("commands", "default"))
"""The fields of ``map.json`` that ``map.md`` and ``map.png`` are drawn from."""
CONTROLLER_KEYS = (("oracle",), ("robust",), ("tune_s",), ("pass_rate", "oracle"), ("pass_rate", "robust"),
                   ("pass_rate", "default"))


def _missing(doc, keys) -> str | None:
    """The first of ``keys`` (paths into nested dicts) that ``doc`` lacks, as ``a.b``; ``None`` if none."""
    for path in keys:
        node = doc
        for k in path:
            if not isinstance(node, dict) or k not in node:
                return ".".join(path)
            node = node[k]
    return None


def _problem(doc) -> str | None:
    """What keeps ``doc`` (a parsed ``map.json``) from being drawn, or ``None``."""
    if not isinstance(doc, dict):
        return f"is a JSON {type(doc).__name__}, not an object"
    missing = _missing(doc, MAP_KEYS)
    if missing:
        return f"lacks {missing}"
    ctrls = doc["controllers"]
    if not isinstance(ctrls, dict) or not ctrls:
        return "has no controllers"
    missing = next((f"controllers.{c}.{m}" for c, r in ctrls.items() if (m := _missing(r, CONTROLLER_KEYS))), None)
    if missing:
        return f"lacks {missing}"
    n = {len(v) if isinstance(v, list) else -1 for v in doc["design"]["columns"].values()}
    if len(n) != 1 or min(n) < 1:
        return "has design.columns that are not lists of one length >= 1"
    return None


def read_map(path: str | Path) -> dict:
    """A ``map.json`` with every field :func:`markdown` and the plot read.

    Raises:
      ParameterError: a missing file, not JSON, or a missing field (named).
    """
    import json

    f = Path(path)
    bad = lambda why: ParameterError(f"tissue map: --replot: {str(f)!r} {why}; allowed: a map.json written by "
                                     "jaxforce map")
    if not f.is_file():
        raise bad("does not exist")
    try:
        doc = json.loads(f.read_text())
    except (OSError, ValueError) as exc:
        raise bad(f"is not readable JSON ({type(exc).__name__})") from None
    problem = _problem(doc)
    if problem:
        raise bad(problem)
    return doc


def replot(out_dir: str | Path) -> list[Path]:
    """Redraw ``map.png`` and rewrite ``map.md`` from ``map.json`` (no simulation; the manifest and its
    command stay the run's)."""
    from jaxforce.io import atomic_write_text

    from .plots import plot_map

    res = read_map(Path(out_dir) / "map.json")
    manifest = res.get("manifest")
    text = markdown(res, (manifest.get("argv") if isinstance(manifest, dict) else None) or ())
    png = plot_map(res, Path(out_dir) / "map.png")
    md = Path(out_dir) / "map.md"
    atomic_write_text(md, text)
    return [png, md]
