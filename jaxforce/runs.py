"""One simulation job, as the ``simulate`` CLI runs it: build, simulate, check, save.

:func:`run_simulation` is the library function behind ``jaxforce simulate``;
it returns everything in memory, and :func:`save_run` writes ``metrics.json``
(complete config, seed, versions, metrics, stability report, status),
``trajectory.npz`` and the plots.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import numpy as np

from ._pytree import from_dict, to_dict
from .world.contact import Membrane, membrane
from .controllers import controller
from .io import ensure_writable_dir, load_params, manifest, read_mapping, write_json
from .analysis.metrics import as_dict, metrics
from .reference import Reference, paper_duration
from .simulate import SimOptions, diverged, simulate
from .analysis.stability import stability_report
from .validation import check_range
from .world.presets import world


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
      preload: reference offset ``F_pre``, N.
      duration: s (``None``: the paper's 10 s at 0.2 Hz, else 5 s).
      seed: noise seed (the first of ``seeds``).
      seeds: number of noise seeds (metrics mean and spread when > 1).
      noise: force-sensor noise on.
      x0: initial position, m.
      substeps: RK4 substeps per sample (``None``: the preset's).
      delay: computational delay in samples (``None``: the preset's).
      allow_unstable: simulate gains that fail the Hurwitz test.
    """

    controller: str = "proposed"
    params_file: str | None = None
    world: str = "default"
    membrane: str = "single_layer"
    reference: str = "sinusoid"
    freq: float = 0.5
    peak: float = 0.2
    preload: float = 0.0
    duration: float | None = None
    seed: int = 0
    seeds: int = 1
    noise: bool = True
    x0: float = 0.0
    substeps: int | None = None
    delay: int | None = None
    allow_unstable: bool = False


def _membrane(spec: str) -> Membrane:
    p = Path(spec)
    if p.suffix in (".json", ".toml"):
        data = read_mapping(p, "membrane file")
        return from_dict(Membrane, data.get("membrane", data), where=p.name)
    return membrane(spec)


def build(cfg: SimulateConfig):
    """Objects for a config: ``(controller, params, world, reference, duration)``."""
    check_range("SimulateConfig", "seeds", cfg.seeds, 1, 10_000)
    ctrl = controller(cfg.controller)
    params = ctrl.default_params()
    if cfg.params_file:
        _, params = load_params(cfg.params_file, expect=ctrl.name)
    overrides = {k: v for k, v in (("substeps", cfg.substeps), ("delay", cfg.delay)) if v is not None}
    w = world(cfg.world, **overrides).replace(membrane=_membrane(cfg.membrane))
    if not cfg.noise:
        w = w.replace(sensors=w.sensors.replace(force_noise=0.0))
    ref = Reference(peak=cfg.peak, freq=cfg.freq, offset=cfg.preload, kind=cfg.reference)
    duration = cfg.duration if cfg.duration is not None else paper_duration(cfg.freq)
    return ctrl, params, w, ref, duration


@dataclasses.dataclass
class RunOutput:
    config: SimulateConfig
    controller: Any
    params: Any
    world: Any
    result: Any  # SimResult of the first seed
    metrics: dict  # metrics of the first seed
    seed_metrics: list  # one dict per seed
    stability: Any
    diverged: list


def run_simulation(cfg: SimulateConfig) -> RunOutput:
    """Simulate ``cfg`` (all seeds batched with vmap) and check stability."""
    ctrl, params, w, ref, duration = build(cfg)
    key = jax.random.PRNGKey(cfg.seed)
    res = simulate(ctrl, params, w, ref, key, duration=duration, x0=cfg.x0, allow_unstable=cfg.allow_unstable)
    seed_metrics = [as_dict(metrics(res))]
    if cfg.seeds > 1:
        keys = jax.vmap(jax.random.PRNGKey)(np.arange(cfg.seed + 1, cfg.seed + cfg.seeds))
        batch = jax.vmap(
            lambda k: simulate(ctrl, params, w, ref, k, duration=duration, x0=cfg.x0,
                               options=SimOptions(record=False), allow_unstable=True)
        )(keys)
        mb = as_dict(metrics(batch))
        seed_metrics += [{k: v[i] for k, v in mb.items()} for i in range(cfg.seeds - 1)]
    rep = stability_report(ctrl, params, w, res)
    return RunOutput(cfg, ctrl, params, w, res, seed_metrics[0], seed_metrics, rep, diverged(res.status))


def summary(out: RunOutput) -> dict:
    """Mean and standard deviation of each metric over the seeds."""
    keys = out.seed_metrics[0].keys()
    arr = {k: np.array([m[k] for m in out.seed_metrics], dtype=float) for k in keys}
    return {k: {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0} for k, v in arr.items()}


def metrics_table(out: RunOutput) -> str:
    """The printed table."""
    s = summary(out)
    n = len(out.seed_metrics)
    rows = [
        ("RMSE", "rmse", "N", 1.0),
        ("MAE", "mae", "N", 1.0),
        ("MaxAE", "maxae", "N", 1.0),
        ("MaxAE", "maxae_pct", "% of 0.2 N", 1.0),
        ("sum|u_NN| (first 5 s)", "effort_nn", "V", 1.0),
        ("sum|u_s| (first 5 s)", "effort_s", "V", 1.0),
        ("RBFNN share of u_n", "nn_share", "%", 100.0),
        ("Theorem 1: rho_hat >= |eps|", "thm1_fraction", "% of steps", 100.0),
    ]
    c = out.config
    head = (f"{out.controller.name} | {c.world} world | membrane {c.membrane} | {c.reference} "
            f"{c.freq:g} Hz | {n} seed{'s' if n > 1 else ''} from {c.seed}")
    lines = [head, "-" * len(head), f"{'metric':32s} {'value':>12s} {'spread (std)':>13s}  unit"]
    for label, key, unit, scale in rows:
        m = s[key]
        spread = f"{scale * m['std']:13.4g}" if n > 1 else f"{'-':>13s}"
        lines.append(f"{label:32s} {scale * m['mean']:12.4g} {spread}  {unit}")
    return "\n".join(lines)


def save_run(out: RunOutput, directory: str | Path, plot: bool = True) -> list[Path]:
    """Write ``metrics.json``, ``trajectory.npz`` and (optionally) ``tracking.png``, ``control.png``."""
    d = ensure_writable_dir(directory)
    tr = out.result.traj
    np.savez_compressed(d / "trajectory.npz", **{k: np.asarray(v) for k, v in tr._asdict().items()})
    doc = manifest(
        {"simulate": dataclasses.asdict(out.config), "params": to_dict(out.params), "world": to_dict(out.world)},
        seed=out.config.seed,
        controller=out.controller.name,
        metrics=out.metrics,
        seeds=list(range(out.config.seed, out.config.seed + out.config.seeds)),
        seed_metrics=out.seed_metrics,
        summary=summary(out),
        stability=out.stability.as_dict(),
        status={"ok": not out.diverged, "diverged": out.diverged},
    )
    write_json(d / "metrics.json", doc)
    files = [d / "metrics.json", d / "trajectory.npz"]
    if plot:
        from .plotting import plot_control, plot_tracking

        c = out.config
        title = f"{out.controller.name}, {c.membrane}, {c.freq:g} Hz ({c.world} world, seed {c.seed})"
        files.append(plot_tracking(tr, d / "tracking.png", title=title))
        files.append(plot_control(tr, d / "control.png", title=title))
    return files
