"""A run of ``jaxforce experiment``: the parts it needs, each computed or reused, then ``REPORT.md``.

A run is made of *parts* (``table1``, ``table2``, ``effort``, ``robustness``,
``figures``; :mod:`experiments.parts`), each writing its files as soon as it
is done, then ``REPORT.md`` from the parts' JSON. A part is reused only if
its ``<part>.json`` carries this config's fingerprint
(:mod:`experiments.fingerprint`); a part made by another config is computed
again, and ``force`` recomputes everything. An interrupted ``all`` thus keeps
what it finished, and a changed config never leaves stale numbers behind.

:func:`run_tuned` is the fair comparison: every part with the defaults and
with one tuned gain set per controller (:mod:`experiments.tuned`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Sequence

import jaxforce as jf
import jaxforce.io

from . import fingerprint as fpr
from .config import MEMBRANES, Condition, Config  # noqa: F401  (re-exported: the runner's public names)
from .parts import PART_FUNCS, PARTS, stats_of  # noqa: F401
from .simulations import RunSet, Simulations  # noqa: F401

EXPERIMENTS = PARTS + ("all",)
NEED_PROPOSED = ("table2", "effort")  # parts about the proposed controller alone
STATUS = {"done": "computed", "skipped": "reused (same config)", "recomputed": "computed again (made by another config)",
          "forced": "computed again (--force)"}


def parts_for(experiment: str) -> tuple[str, ...]:
    """The parts an experiment name stands for; raises for unknown names."""
    if experiment not in EXPERIMENTS:
        raise jf.ParameterError(f"experiment {experiment!r} is unknown; allowed: {list(EXPERIMENTS)}")
    return PARTS if experiment == "all" else (experiment,)


def part_path(cfg: Config, part: str) -> Path:
    return cfg.out / f"{part}.json"


def _needs(cfg: Config, part: str) -> str:
    """``"skipped"``, ``"done"`` (to compute) or ``"recomputed"`` (to compute over another config's files)."""
    st = fpr.state(part_path(cfg, part), fpr.fingerprint(cfg.as_dict(), part))
    if st == "match":
        return "forced" if cfg.force else "skipped"
    return "done" if st == "missing" else "recomputed"


def _remove_old_figures(cfg: Config) -> None:
    """Delete the figure files an earlier ``figures`` part listed (other formats would linger)."""
    try:
        old = json.loads(part_path(cfg, "figures").read_text()).get("files", [])
    except (OSError, ValueError, AttributeError):
        return
    for f in old:
        p = cfg.out / f
        if p.is_file() and p.resolve().is_relative_to(cfg.out.resolve()):
            p.unlink()


STALE_WITH_NEW_NUMBERS = ("REPORT.md", "claims.json", "comparison.json")
"""The files that summarise every part (``comparison.json``: with the tuned sets, :func:`run_tuned` writes it
again): removed before a part is computed, so that neither an interruption nor a config whose other parts
are missing leaves them describing numbers that are no longer in the folder."""

PROVENANCE = ("git", "versions", "argv", "xla_flags", "created")
"""The manifest fields that say what made a part's numbers (:func:`made_by`)."""


def made_by() -> dict:
    """This process's provenance (the :data:`PROVENANCE` fields of :func:`jaxforce.io.manifest`),
    stored with every part it computes."""
    man = jf.io.manifest({})
    return {k: man[k] for k in PROVENANCE}


def parts_made_by(cfg: Config, plan) -> dict:
    """Per part of ``plan`` (part names), the provenance of the run that computed the numbers now in ``cfg.out``.

    A part computed by this run, or reused, carries its own (``<part>.json``'s ``made_by``). A reused
    part written before parts carried one takes it from the previous ``manifest.json`` when that run
    computed it; else None. So an invocation that reuses every part does not replace the record of
    the run that made them by its own commit and versions.
    """
    try:
        old = json.loads((cfg.out / "manifest.json").read_text())
    except (OSError, ValueError):
        old = {}
    out = {}
    for p in plan:
        try:
            own = json.loads(part_path(cfg, p).read_text()).get("made_by")
        except (OSError, ValueError, AttributeError):
            own = None
        if own is None:
            own = (old.get("parts_made_by") or {}).get(p)
        if own is None and (old.get("parts") or {}).get(p, "skipped") != "skipped":
            own = {k: old.get(k) for k in PROVENANCE}
        out[p] = own
    return out


def all_current(cfg: Config) -> bool:
    """Whether every part's files in ``cfg.out`` were made by this config."""
    return all(fpr.state(part_path(cfg, p), fpr.fingerprint(cfg.as_dict(), p)) == "match" for p in PARTS)


def run(cfg: Config, experiment: str = "all", progress: bool = True, extra_report: str = "") -> dict:
    """Run ``experiment`` (a part or ``all``), writing every file into ``cfg.out``.

    Args:
      cfg: the run's config.
      experiment: a part name or ``all``.
      progress: show a progress bar.
      extra_report: Markdown appended to ``REPORT.md`` (the tuned comparison).

    Returns:
      ``{"parts": {part: "done" | "skipped" | "recomputed" | "forced"}, "elapsed_s", "report": path or None, ...}``
      (the keys of :data:`STATUS`).

    Raises:
      ParameterError: unknown experiment, unwritable folder, a part that needs
        a controller the run does not have.
    """
    from tqdm.auto import tqdm

    from . import report

    parts = parts_for(experiment)
    needs_proposed = [p for p in parts if p in NEED_PROPOSED]
    if needs_proposed and "proposed" not in cfg.controllers:
        raise jf.ParameterError(f"controllers = {','.join(cfg.controllers)!r}: the parts {needs_proposed} need "
                                "'proposed' among them")
    jf.io.ensure_writable_dir(cfg.out)
    t0, c0 = time.perf_counter(), time.process_time()
    load0 = _loadavg()
    plan = {p: _needs(cfg, p) for p in parts}
    # Trajectories only when the figures are drawn (the tables need the accumulators alone).
    sims = Simulations(cfg, record=plan.get("figures", "skipped") != "skipped")
    conf = cfg.as_dict()
    if any(v != "skipped" for v in plan.values()):
        # numbers are about to change: a report of the old ones must not survive an interruption
        for stale in STALE_WITH_NEW_NUMBERS:
            (cfg.out / stale).unlink(missing_ok=True)
    bar = tqdm(parts, desc="experiment", unit="part", disable=not progress)
    for part in bar:
        bar.set_postfix_str(part)
        if plan[part] == "skipped":
            continue
        if part == "figures":
            _remove_old_figures(cfg)
        tp = time.perf_counter()
        data = PART_FUNCS[part](sims)
        data["elapsed_s"] = time.perf_counter() - tp
        data["config"] = conf
        data["fingerprint"] = fpr.fingerprint(conf, part)
        data["made_by"] = made_by()
        report.write_part(cfg.out, part, data)
    elapsed = time.perf_counter() - t0
    result = {"parts": plan, "elapsed_s": elapsed, "cpu_s": time.process_time() - c0, "sim_seconds": sims.sim_seconds,
              "cores": os.cpu_count(), "loadavg_start": load0, "loadavg_end": _loadavg(), "report": None}
    # the folder's parts, this invocation's and those of earlier ones still on disk
    present = [p for p in PARTS if p in plan or part_path(cfg, p).is_file()]
    man = jf.io.manifest(conf, seed=None, seeds=list(range(cfg.seeds)), experiment=experiment, parts=plan,
                         fingerprints={p: fpr.stored(part_path(cfg, p)) for p in present}, elapsed_s=elapsed,
                         cpu_s=result["cpu_s"], cores=result["cores"], loadavg_start=load0,
                         parts_made_by=parts_made_by(cfg, present))
    jf.io.write_json(cfg.out / "manifest.json", man)
    if all_current(cfg):
        result["report"] = str(report.write_report(cfg.out, run_info=result, extra=extra_report))
    else:  # a report from another config's parts would contradict this run's numbers
        for stale in STALE_WITH_NEW_NUMBERS:
            (cfg.out / stale).unlink(missing_ok=True)
    result["elapsed_s"] = time.perf_counter() - t0
    return result


def tuned_config(cfg: Config, tuned_dir: Path) -> Config:
    """``cfg`` with every controller's tuned set from ``tuned_dir``, writing into ``cfg.out/tuned-<name>``."""
    from . import tuned

    params, files = tuned.load_sets(tuned_dir, cfg.controllers)
    name = Path(tuned_dir).resolve().name
    return dataclasses.replace(cfg, out=cfg.out / f"tuned-{name}", params=params, param_files=files,
                               label=f"tuned ({Path(tuned_dir)})")


def run_tuned(cfg: Config, tuned_dirs: Path | str | Sequence[Path | str], experiment: str = "all",
              progress: bool = True) -> dict:
    """The fair comparison: ``experiment`` with the defaults (``cfg``) and with each folder of tuned sets.

    Every folder's report gets a section with the paper's claims for the defaults and its sets side
    by side and the box pass rates (:func:`experiments.fair.load_summary_for`); the defaults' report
    gets one section per folder, and ``comparison.json`` one entry per folder name.

    Returns:
      ``defaults`` (the defaults' run), ``tuned`` and ``tuned_out`` (per folder name: its run and its
      output folder), ``report`` and ``tuned_reports`` (paths, once every part is current).

    Raises:
      ParameterError: a missing or wrong tuned file, or two folders of the same name (before anything
        is simulated).
    """
    from . import fair

    if cfg.params:
        raise jf.ParameterError(f"--params ({', '.join(cfg.params)}) and --tuned were both given; the tuned "
                                "comparison uses the defaults and the tuned sets only")
    dirs = [Path(tuned_dirs)] if isinstance(tuned_dirs, (str, Path)) else [Path(d) for d in tuned_dirs]
    names = [d.resolve().name for d in dirs]
    if not dirs or len(set(names)) < len(names):
        raise jf.ParameterError(f"--tuned-dir = {[str(d) for d in dirs]}; allowed: one or more folders with "
                                "distinct names (each writes OUT/tuned-<name>)")
    tcfgs = {n: tuned_config(cfg, d) for n, d in zip(names, dirs)}
    summaries = {n: fair.load_summary_for(d) for n, d in zip(names, dirs)}
    first = run(cfg, experiment, progress)
    runs = {n: run(t, experiment, progress) for n, t in tcfgs.items()}
    out = {"defaults": first, "tuned": runs, "tuned_out": {n: str(t.out) for n, t in tcfgs.items()},
           "report": None, "tuned_reports": {}}
    if all_current(cfg) and all(all_current(t) for t in tcfgs.values()):
        from . import report

        sections = {n: fair.markdown(cfg.out, tcfgs[n].out, d, summaries[n]) for n, d in zip(names, dirs)}
        # the defaults' report holds every section: a summary file shared by two folders is shown once
        files = [(summaries[n] or {}).get("file") for n in names]
        combined = [sections[n] if f is None or f not in files[:i] else
                    fair.markdown(cfg.out, tcfgs[n].out, d, summaries[n], shown_above=True)
                    for i, (n, d, f) in enumerate(zip(names, dirs, files))]
        out["report"] = str(report.write_report(cfg.out, run_info=dict(first), extra="\n".join(combined)))
        for n, t in tcfgs.items():
            out["tuned_reports"][n] = str(report.write_report(t.out, run_info=dict(runs[n]), extra=sections[n]))
        jf.io.write_json(cfg.out / "comparison.json",
                         {n: fair.comparison(cfg.out, tcfgs[n].out, d, summaries[n]) for n, d in zip(names, dirs)})
    return out


def _loadavg() -> float | None:
    try:
        return os.getloadavg()[0]
    except (OSError, AttributeError):  # pragma: no cover - not on every platform
        return None


def load_part(out: Path, part: str) -> dict:
    return json.loads((Path(out) / f"{part}.json").read_text())
