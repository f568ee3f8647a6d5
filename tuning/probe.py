"""Landscape probe: the exact-sign training objective at +-steps along each tuned coordinate.

    python -m tuning.probe --config tuning/configs/robust_membranes.toml            # steps 0.25 and 0.5
    python -m tuning.probe --config ... --steps 0.1 0.25 1.0 --out tuning/results/robust_membranes
    python -m tuning.probe --config ... --start runs/tune/baseline_params.json   # around a tuned point

A local gradient method needs the objective to be smooth on the scale of its
steps. This command evaluates the configured objective (exact sign, the full
training set, fixed noise seeds) at the start point ``z0`` (the config's
``start_params``, or ``--start``'s parameter file, e.g. a tuning run's
``baseline_params.json`` or ``gradient_params.json``) and at
``z0 +- step`` along each tuned coordinate of ``z`` (log-gain units for the
positive gains), and flags the start as a *local maximum* along a coordinate
when both neighbours are lower: there the pathwise gradient describes
wiggles, not the trend (docs/tuning.md, "Gradient estimators" and "Trust region").
Writes ``probe.json`` and ``probe.md`` into ``--out`` (if given) with the config, the seed,
every value and the run's manifest.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path


def probe(cfg, steps=(0.25, 0.5), progress: bool = True) -> dict:
    """The exact training objective at ``z0`` and at ``z0 +- s e_k`` for each step ``s`` and coordinate ``k``."""
    import jax.numpy as jnp
    import numpy as np
    from tqdm import tqdm

    from .pipeline import setup

    S = setup(cfg)
    z0 = {k: jnp.asarray(v) for k, v in S.reparam.init(S.params0).items()}
    names = [k for k in sorted(z0) if np.size(z0[k]) == 1]
    start = S.eval_train(z0)
    rows = []
    bar = tqdm(total=len(names) * len(steps) * 2, desc="probe", disable=not progress)
    for k in names:
        row = {"param": k, "values": {}}
        for s in steps:
            for sign in (-1, 1):
                z = dict(z0)
                z[k] = z0[k] + sign * s
                row["values"][f"{sign * s:+g}"] = S.eval_train(z)
                bar.update(1)
        lo = [row["values"][f"{-s:+g}"] for s in steps]
        hi = [row["values"][f"{s:+g}"] for s in steps]
        row["local_max_at_steps"] = [float(s) for s, a, b in zip(steps, lo, hi) if a < start and b < start]
        rows.append(row)
    bar.close()
    return {"config": cfg.name, "seed": cfg.seed, "steps": list(steps), "start": start, "rows": rows,
            "note": "exact-sign training objective; z-units (log of the gain for positive gains)"}


def table(res: dict) -> str:
    cols = [f"{sign * s:+g}" for s in res["steps"] for sign in (-1, 1)]
    out = [f"start: {res['start']:.4f}", "| param | " + " | ".join(cols) + " | local max at steps |",
           "|---|" + "---|" * len(cols) + "---|"]
    for r in res["rows"]:
        vals = " | ".join(f"{r['values'][c]:.4f}" for c in cols)
        out.append(f"| `{r['param']}` | {vals} | {', '.join(f'{s:g}' for s in r['local_max_at_steps']) or '-'} |")
    return "\n".join(out)


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded

    return guarded("python -m tuning.probe", lambda: _main(argv))


def _main(argv) -> int:
    from jaxforce.validation import ParameterError, Parser  # usage errors in one line, exit code 2
    ap = Parser(prog="python -m tuning.probe", description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True, help="tuning config (TOML), e.g. tuning/configs/robust_membranes.toml")
    ap.add_argument("--steps", type=float, nargs="+", default=[0.25, 0.5],
                    help="steps along each coordinate of z, in log-gain units (z = log of the gain for positive "
                         "gains); finite and > 0 (default 0.25 0.5)")
    ap.add_argument("--start", default=None, metavar="FILE",
                    help="parameter file (JSON) to probe around, e.g. a tuning run's baseline_params.json "
                         "(default: the config's start_params, else the controller's defaults)")
    ap.add_argument("--out", default=None, help="folder for probe.json / probe.md (default: print only)")
    ap.add_argument("--force", action="store_true", help="replace a probe.json of another probe (config, steps) in --out")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    bad = [s for s in a.steps if not (math.isfinite(s) and 0 < s <= 10)]
    if bad:
        raise ParameterError(f"--steps = {bad[0]:g} is outside the allowed range: z-steps in (0, 10] (log-gain "
                             "units: 10 is a factor e^10 on a gain)")
    from . import config as tconfig

    if a.start and not Path(a.start).is_file():
        raise ParameterError(f"--start = {a.start!r}: no such parameter file; allowed: a parameter file (JSON) "
                             "of the config's controller, e.g. a tuning run's baseline_params.json")
    cfg = tconfig.load(a.config, {"start_params": a.start} if a.start else None)
    config = {"config": a.config, "name": cfg.name, "steps": list(a.steps)}
    if a.start:  # (probes of the config's own start keep the study record they had before --start)
        config["start_params"] = str(cfg.start_params)
    if a.out:  # before the probe runs: a folder that cannot take the files, or another probe's file
        from jaxforce.io import ensure_writable_dir
        from jaxforce.rundir import check_same_study

        old = ensure_writable_dir(a.out) / "probe.json"
        if old.exists() and not a.force:
            check_same_study(old, lambda doc: doc["manifest"]["config"], config, "landscape probe")
    from jaxforce._xla.flags import apply

    apply()
    import jax

    jax.config.update("jax_enable_x64", cfg.dtype == "float64")
    res = probe(cfg, tuple(a.steps), progress=not a.quiet)
    md = table(res)
    print(md)
    if a.out:
        from jaxforce.io import atomic_write_text, manifest

        out = Path(a.out)
        doc = {**res, "manifest": manifest(config, seed=cfg.seed)}
        atomic_write_text(out / "probe.json", json.dumps(doc, indent=2))
        start = f" --start {a.start}" if a.start else ""
        atomic_write_text(out / "probe.md", f"# Landscape probe: {cfg.name}\n\n`python -m tuning.probe --config "
                                            f"{a.config}{start} --steps {' '.join(f'{s:g}' for s in a.steps)}`"
                                            f"\n\n{md}\n")
        print(f"wrote {out / 'probe.json'} and probe.md")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
