"""One simulation job, as the ``simulate`` CLI runs it: build and check, simulate, summarise, save.

* :func:`build` turns a :class:`SimulateConfig` into objects and checks
  everything that can be checked before compiling (values, the start inside
  the stage travel, a reference that is not zero everywhere, the Hurwitz test).
* :func:`run_simulation` simulates every seed and returns everything in memory.
* :func:`summary` is the machine-readable result (``--json``); a diverged seed
  has no metrics (``null``), only its status, step and time.
* :func:`save_run` writes ``metrics.json`` (manifest, config, metrics,
  stability, status), ``trajectory.npz`` and the figures.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import numpy as np

from ._pytree import from_dict, to_dict
from .controllers import controller
from .io import atomic_savez, ensure_writable_dir, load_membrane, load_params, manifest, write_json
from .analysis.metrics import as_dict, metrics
from .reference import Reference, check_nonzero, describe, paper_duration
from .simulate import SimOptions, Trajectory, diverged, n_steps_for, simulate
from .analysis.stability import stability_report
from .analysis.status import parse_items, thresholds_from
from .validation import ParameterError, check_int
from .world.presets import check_start, world


@dataclasses.dataclass
class SimulateConfig:
    """What to simulate (every field has a default: the embedded default run).

    Attributes:
      controller: controller name.
      params_file: parameter file (``None``: the controller's defaults).
      world: world preset.
      membrane: membrane preset name, or a JSON/TOML file with Membrane fields.
      reference: reference kind.
      freq: reference frequency, Hz.
      peak: reference peak, N.
      offset: reference offset (preload) ``F_pre``, N.
      duration: s (``None``: the paper's 10 s at 0.2 Hz, else 5 s).
      seed: noise seed (the first of ``seeds``).
      seeds: number of noise seeds (metrics mean and spread when > 1).
      noise: force-sensor noise on.
      x0: initial position, m.
      substeps: RK4 substeps per sample (``None``: the preset's).
      delay: computational delay in samples (``None``: the preset's).
      allow_unstable: simulate gains that fail the Hurwitz test.
      status: status thresholds as ``KEY=VALUE`` strings (:class:`jaxforce.StatusThresholds`
        fields; ``()``: the defaults; docs/statuses.md).
    """

    controller: str = "proposed"
    params_file: str | None = None
    world: str = "default"
    membrane: str = "single_layer"
    reference: str = "sinusoid"
    freq: float = 0.5
    peak: float = 0.2
    offset: float = 0.0
    duration: float | None = None
    seed: int = 0
    seeds: int = 1
    noise: bool = True
    x0: float = 0.0
    substeps: int | None = None
    delay: int | None = None
    allow_unstable: bool = False
    status: tuple[str, ...] = ()

    def options(self, **kw) -> SimOptions:
        """The :class:`SimOptions` of this run (its status thresholds; ``kw``: other fields)."""
        return SimOptions(status=thresholds_from(parse_items(self.status or ()), "--status"), **kw)


def build(cfg: SimulateConfig):
    """Objects for a config, every check done: ``(controller, params, world, reference, duration)``.

    Raises:
      ParameterError: any bad value, a start outside the stage travel, a
        reference that is zero everywhere without preload, gains failing the
        Hurwitz test (unless ``allow_unstable``).
    """
    check_int("SimulateConfig", "seeds", cfg.seeds, 1, 10_000)
    check_int("SimulateConfig", "seed", cfg.seed, 0, 2**31 - 1 - cfg.seeds)
    cfg.options()  # the status thresholds
    # (freq, peak and offset are range-checked by Reference, x0 by check_start: each names its allowed range)
    ctrl = controller(cfg.controller)
    params = ctrl.default_params()
    if cfg.params_file:
        _, params = load_params(cfg.params_file, expect=ctrl.name)
    overrides = {k: v for k, v in (("substeps", cfg.substeps), ("delay", cfg.delay)) if v is not None}
    w = world(cfg.world, **overrides).replace(membrane=load_membrane(cfg.membrane))
    if not cfg.noise:
        w = w.replace(sensors=w.sensors.replace(force_noise=0.0))
    check_start(w, cfg.x0)
    ref = Reference(peak=cfg.peak, freq=cfg.freq, offset=cfg.offset, kind=cfg.reference)
    duration = cfg.duration if cfg.duration is not None else paper_duration(cfg.freq)
    n_steps_for(duration, w)  # checks the duration
    check_nonzero(ref, duration, w.Ts)
    if not cfg.allow_unstable:
        ctrl.check(params)
    return ctrl, params, w, ref, duration


def fingerprint_config(cfg: SimulateConfig, built: tuple | None = None) -> dict:
    """Everything that determines a run's results (for :mod:`jaxforce.rundir`): the resolved
    controller parameters, world and reference, not only the file names that gave them.

    ``built``: the result of :func:`build` if the caller has it."""
    ctrl, params, w, ref, duration = built or build(cfg)
    # (no thresholds given: the key is left out, so run folders written before --status existed still resume)
    sim = {k: v for k, v in dataclasses.asdict(cfg).items() if k != "params_file" and not (k == "status" and not v)}
    if cfg.status:
        sim["status_thresholds"] = dataclasses.asdict(cfg.options().status)
    return {"simulate": sim,
            "controller": ctrl.name, "params": to_dict(params), "world": to_dict(w), "reference": to_dict(ref),
            "duration": duration, "x64": bool(jax.config.jax_enable_x64)}


@dataclasses.dataclass
class RunOutput:
    """A finished run in memory.

    Attributes:
      config: what was asked.
      controller, params, world, reference, duration: the built objects.
      result: :class:`~jaxforce.SimResult` of the first seed (with the trajectory).
      seed_metrics: one metrics dict per seed (``None`` for a diverged seed).
      seed_status: one ``{"seed", "ok", "step", "t", "reason"}`` per seed.
      stability: :class:`~jaxforce.StabilityReport` of the first seed.
    """

    config: SimulateConfig
    controller: Any
    params: Any
    world: Any
    reference: Any
    duration: float
    result: Any
    seed_metrics: list
    seed_status: list
    stability: Any

    @property
    def diverged(self) -> list:
        """The status records of the diverged seeds."""
        return [s for s in self.seed_status if not s["ok"]]


def _status(seed: int, status, Ts: float) -> dict:
    """``ok`` is False only for a divergence; a diagnosis (limit cycle, saturation, ...) of a finished run is kept."""
    from .simulate import diagnosed

    notes = [{"name": name, "step": step, "t": step * Ts} for _, step, name in diagnosed(status)]
    bad = diverged(status)
    if not bad:
        return {"seed": seed, "ok": True, "step": None, "t": None, "reason": None, "diagnosis": notes}
    _, step, why = bad[0]
    return {"seed": seed, "ok": False, "step": step, "t": step * Ts, "reason": why, "diagnosis": notes}


def run_simulation(cfg: SimulateConfig, built: tuple | None = None) -> RunOutput:
    """Simulate ``cfg`` (all seeds batched with vmap) and check stability (``built``: see :func:`build`)."""
    ctrl, params, w, ref, duration = built or build(cfg)
    key = jax.random.PRNGKey(cfg.seed)
    res = simulate(ctrl, params, w, ref, key, duration=duration, x0=cfg.x0, options=cfg.options(), allow_unstable=True)
    seed_metrics = [as_dict(metrics(res))]
    seed_status = [_status(cfg.seed, res.status, w.Ts)]
    if cfg.seeds > 1:
        keys = jax.vmap(jax.random.PRNGKey)(np.arange(cfg.seed + 1, cfg.seed + cfg.seeds))
        batch = jax.vmap(
            lambda k: simulate(ctrl, params, w, ref, k, duration=duration, x0=cfg.x0,
                               options=cfg.options(record=False), allow_unstable=True)
        )(keys)
        mb = as_dict(metrics(batch))
        seed_metrics += [{k: v[i] for k, v in mb.items()} for i in range(cfg.seeds - 1)]
        seed_status += [_status(cfg.seed + 1 + i, jax.tree_util.tree_map(lambda a, i=i: a[i], batch.status), w.Ts)
                        for i in range(cfg.seeds - 1)]
    # A diverged run's sums cover only the steps before the divergence: not a result to report.
    seed_metrics = [m if st["ok"] else None for m, st in zip(seed_metrics, seed_status)]
    rep = stability_report(ctrl, params, w, res)
    return RunOutput(cfg, ctrl, params, w, ref, duration, res, seed_metrics, seed_status, rep)


METRIC_ROWS = (
    # label, key, unit, scale
    ("RMSE", "rmse", "N", 1.0),
    ("MAE", "mae", "N", 1.0),
    ("MaxAE", "maxae", "N", 1.0),
    ("MaxAE", "maxae_pct", "% of 0.2 N", 1.0),
    ("MaxAE at t", "maxae_t", "s", 1.0),
    ("sum|u_NN| (first {window:g} s)", "effort_nn", "V", 1.0),
    ("sum|u_s| (first {window:g} s)", "effort_s", "V", 1.0),
    ("RBFNN share of u_n", "nn_share", "%", 100.0),
    ("Theorem 1: rho_hat >= |eps|", "thm1_fraction", "% of steps", 100.0),
)
"""The metrics ``jaxforce simulate`` reports, with their units as printed (``{window}``: the effort
window, ``SimOptions.effort_window`` or the run's duration if shorter). The Theorem 1 row is left out
for a controller without the adaptive SMC."""

METRIC_UNITS = {"rmse": "N", "mae": "N", "maxae": "N", "maxae_pct": "%", "maxae_t": "s", "effort_nn": "V",
                "effort_s": "V", "nn_share": "-", "tv_u": "V", "max_F": "N", "thm1_fraction": "-",
                "v_decrease_fraction": "-", "e_trend": "1/s"}


def summary(out: RunOutput) -> dict:
    """The machine-readable result (what ``--json`` prints): status, metrics mean/std/unit, stability.

    ``status`` is ``ok`` when every seed's run status is ``ok``, ``diverged`` when any seed diverged,
    else ``diagnosed`` (a limit cycle, lost contact, saturation or a large error: docs/statuses.md; the
    run went to the end, but it is not a force-control result). ``metrics`` is ``null`` when any seed
    diverged: partial sums are not results. ``diverged`` lists each diverged seed with step, time and
    reason, ``diagnosis`` each diagnosed one with its class, step and time.
    """
    c = out.config
    ok = not out.diverged
    diagnosis = [{"seed": s["seed"], **d} for s in out.seed_status for d in s["diagnosis"]]
    mets = None
    if ok:
        keys = out.seed_metrics[0].keys()
        arr = {k: np.array([m[k] for m in out.seed_metrics], dtype=float) for k in keys}
        mets = {k: {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                    "unit": METRIC_UNITS.get(k, "")} for k, v in arr.items()}
    return {
        "command": "simulate",
        "status": "diverged" if not ok else "diagnosed" if diagnosis else "ok",
        "controller": out.controller.name,
        "world": c.world,
        "membrane": c.membrane,
        "reference": describe(out.reference),
        "duration_s": out.duration,
        "seeds": [s["seed"] for s in out.seed_status],
        "diverged": out.diverged,
        "diagnosis": diagnosis,
        "metrics": mets,
        "stability_ok": bool(out.stability.ok),
        "theorem1_applies": bool(out.stability.theorem1_applies),
    }


def format_summary(doc: dict) -> str:
    """The printed table of a :func:`summary` (a diverged run says DIVERGED, with step and time, instead)."""
    n = len(doc["seeds"])
    head = (f"{doc['controller']} | {doc['world']} world | membrane {doc['membrane']} | {doc['reference']} | "
            f"{n} seed{'s' if n > 1 else ''} from {doc['seeds'][0]}")
    lines = [head, "-" * len(head)]
    if doc["status"] == "diverged":
        for d in doc["diverged"]:
            lines.append(f"DIVERGED: seed {d['seed']}: {d['reason']} at step {d['step']} (t = {d['t']:.4f} s)")
        lines.append(f"no metrics: {len(doc['diverged'])} of {n} seed(s) diverged, and the sums before a "
                     "divergence are not a result")
        return "\n".join(lines)
    lines.append(f"{'metric':32s} {'value':>12s} {'spread (std)':>13s}  unit")
    window = min(SimOptions().effort_window, doc["duration_s"])
    for label, key, unit, scale in METRIC_ROWS:
        if key == "thm1_fraction" and not doc.get("theorem1_applies", True):
            continue
        label = label.format(window=window)
        m = doc["metrics"][key]
        spread = f"{scale * m['std']:13.4g}" if n > 1 else f"{'-':>13s}"
        lines.append(f"{label:32s} {scale * m['mean']:12.4g} {spread}  {unit}")
    for d in doc.get("diagnosis", []):
        lines.append(f"NOT OK: seed {d['seed']}: {d['name']} from step {d['step']} (t = {d['t']:.4f} s); "
                     "the metrics cover the whole run, but it is not a force-control result (docs/statuses.md)")
    return "\n".join(lines)


def metrics_table(out: RunOutput) -> str:
    """The printed table of a run (:func:`format_summary` of :func:`summary`)."""
    return format_summary(summary(out))


def save_results(out: RunOutput, directory: str | Path, argv: list[str] | None = None) -> list[Path]:
    """Write ``metrics.json`` (manifest, config, per-seed metrics and status, summary, stability) and
    ``trajectory.npz`` (every :class:`~jaxforce.Trajectory` field of the first seed)."""
    d = ensure_writable_dir(directory)
    tr = out.result.traj
    atomic_savez(d / "trajectory.npz", compressed=True, **{k: np.asarray(v) for k, v in tr._asdict().items()})
    extra = {"argv": argv} if argv is not None else {}
    summ = summary(out)
    doc = manifest(
        {"simulate": dataclasses.asdict(out.config), "params": to_dict(out.params), "world": to_dict(out.world)},
        seed=out.config.seed,
        controller=out.controller.name,
        metrics=out.seed_metrics[0],
        seeds=[s["seed"] for s in out.seed_status],
        seed_metrics=out.seed_metrics,
        seed_status=out.seed_status,
        summary=summ,
        stability=out.stability.as_dict(),
        stability_table=out.stability.table(),
        status={"ok": summ["status"] == "ok", "diverged": out.diverged, "diagnosis": summ["diagnosis"]},
        **extra,
    )
    write_json(d / "metrics.json", doc)
    return [d / "metrics.json", d / "trajectory.npz"]


def save_plots(directory: str | Path, traj: Trajectory, doc: dict, formats=("png",), dpi: int = 150) -> list[Path]:
    """``tracking.*`` and ``control.*`` of the first seed, with its divergence marked (``doc``: a :func:`summary`)."""
    from .plotting import plot_control, plot_tracking

    d = Path(directory)
    first = next((x for x in doc["diverged"] if x["seed"] == doc["seeds"][0]), None)
    at, why = (first["t"], first["reason"]) if first else (None, "")
    title = f"{doc['controller']}, membrane {doc['membrane']}, {doc['reference']} ({doc['world']} world, " \
            f"seed {doc['seeds'][0]})"
    files = plot_tracking(traj, d / "tracking", title=title, formats=formats, dpi=dpi, diverged_at=at, diverged_why=why)
    files += plot_control(traj, d / "control", title=title, formats=formats, dpi=dpi, diverged_at=at, diverged_why=why)
    return files


def save_run(out: RunOutput, directory: str | Path, plot: bool = True, formats=("png",), dpi: int = 150,
             argv: list[str] | None = None) -> list[Path]:
    """:func:`save_results`, then (with ``plot``) :func:`save_plots`."""
    files = save_results(out, directory, argv)
    if plot:
        files += save_plots(directory, out.result.traj, summary(out), formats, dpi)
    return files


def load_trajectory(path: str | Path) -> Trajectory:
    """The :class:`~jaxforce.Trajectory` that :func:`save_results` wrote."""
    with np.load(path) as z:
        return Trajectory(**{k: z[k] for k in Trajectory._fields})
