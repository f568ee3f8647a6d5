"""``jaxforce simulate``: one closed-loop run; prints metrics, writes results and figures.

Examples::

    jaxforce simulate --controller pid_dob --freq 1 --seeds 5 --out runs/pid-1hz
    jaxforce simulate --params runs/tune/best_params.json --membrane tissue.json --format png,pdf
    jaxforce simulate --json --no-plot --out runs/check | jq .metrics.rmse.mean
"""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", default=None, help="controller: proposed, wo_smc, pid_dob, mfitsmc or a "
                   "registered one (default: the one --params names, else proposed)")
    p.add_argument("--params", dest="params_file", default=None, metavar="FILE",
                   help="parameter file (JSON/TOML, or the YAML of jaxforce export), e.g. best_params.json from "
                        "jaxforce tune; it names its controller")
    p.add_argument("--world", default="default", help="world preset: default, ideal, harsh (default: default)")
    p.add_argument("--membrane", default="single_layer", metavar="PRESET|FILE",
                   help="membrane preset (single_layer, two_layer) or a JSON/TOML file giving lam [N/m^nu], "
                        "gamma [N s/m^(nu+1)] and nu [-] (all three required)")
    p.add_argument("--reference", default="sinusoid", help="reference kind: sinusoid, step, ramp, chirp "
                   "(default: sinusoid)")
    p.add_argument("--freq", type=float, default=0.5, help="reference frequency, Hz (default: 0.5)")
    p.add_argument("--peak", type=float, default=0.2, help="reference peak, N (default: 0.2)")
    p.add_argument("--offset", "--preload", dest="offset", type=float, default=0.0,
                   help="reference offset (preload) F_pre, N (default: 0)")
    p.add_argument("--duration", type=float, default=None, help="simulated time, s (default: 10 s at 0.2 Hz and "
                   "below, else 5 s, as in the paper)")
    p.add_argument("--seed", type=int, default=0, help="first force-noise seed, an integer >= 0 (default: 0)")
    p.add_argument("--seeds", type=int, default=1, help="number of noise seeds from --seed; metrics are their mean "
                   "and spread (default: 1)")
    p.add_argument("--no-noise", dest="noise", action="store_false", help="turn force-sensor noise off")
    p.add_argument("--x0", type=float, default=0.0, help="initial position, m, inside the stage travel "
                   "[-0.01, 0.01] m (< 0: start out of contact; default: 0, touching)")
    p.add_argument("--substeps", type=int, default=None, help="RK4 substeps per sample (default: the preset's, 10)")
    p.add_argument("--delay", type=int, default=None, help="computational delay, samples (default: the preset's)")
    p.add_argument("--status", action="append", default=None, metavar="KEY=VALUE",
                   help="status threshold (repeatable; a jaxforce.StatusThresholds field, e.g. cycle_band=0.05; "
                        "see docs/statuses.md)")
    p.add_argument("--allow-unstable", action="store_true", help="simulate gains that fail the Hurwitz test")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64",
                   help="floating-point precision (default: float64)")
    p.add_argument("--out", default="runs/simulate", help="output folder (default: runs/simulate)")
    p.add_argument("--force", action="store_true", help="overwrite an output folder that holds another run")
    p.add_argument("--resume", action="store_true", help="continue the run in --out (same config only): reuse "
                   "its results, draw missing figures; an error when there is nothing to resume")
    p.add_argument("--no-plot", dest="plot", action="store_false", help="write no figures")
    p.add_argument("--format", default="png", metavar="FMT[,FMT..]",
                   help="figure formats, comma-separated: png, pdf, svg (default: png)")
    p.add_argument("--dpi", type=int, default=150, help="resolution of PNG figures, dots per inch (default: 150)")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary (JSON) on stdout; the "
                   "human-readable tables go to stderr")


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    from ..rundir import fingerprint, prepare
    from ..plotting import check_dpi, parse_formats
    from ..runs import (SimulateConfig, build, fingerprint_config, format_summary, load_trajectory, run_simulation,
                        save_plots, save_results, summary)

    formats = parse_formats(args.format)  # checked even with --no-plot: bad input is never ignored
    check_dpi(args.dpi)
    fields = SimulateConfig.__dataclass_fields__
    if args.controller is None:  # the controller the parameter file is for, else the default
        from ..io import read_params_file

        args.controller = read_params_file(args.params_file).controller if args.params_file else "proposed"
    cfg = SimulateConfig(**{k: v for k, v in vars(args).items() if k in fields and k != "status"},
                         status=tuple(args.status or ()))
    built = build(cfg)  # every check, before anything compiles
    rd = prepare(args.out, fingerprint_config(cfg, built), command="simulate", force=args.force,
                        resume=args.resume)
    log = sys.stderr if args.json else sys.stdout
    traj = None
    if rd.part_ok("results", rd.fingerprint):
        saved = json.loads((rd.path / "metrics.json").read_text())
        doc, stability = saved["summary"], saved.get("stability_table", "")
        if doc["status"] == "ok" and doc.get("diagnosis"):  # written before diagnosed runs stopped saying ok
            doc = {**doc, "status": "diagnosed"}
        print(f"resumed: the results in {rd.path} match this config; nothing recomputed", file=sys.stderr)
    else:
        out = run_simulation(cfg, built)
        rd = rd.mark_part("results", rd.fingerprint, save_results(out, rd.path, getattr(args, "argv", None)))
        doc, stability, traj = summary(out), out.stability.table(), out.result.traj
    print(format_summary(doc), file=log)
    print("\n" + stability, file=log)
    if args.plot:
        plots_fp = fingerprint({"results": rd.fingerprint, "formats": formats, "dpi": args.dpi})
        if not rd.part_ok("plots", plots_fp):
            traj = traj if traj is not None else load_trajectory(rd.path / "trajectory.npz")
            rd = rd.mark_part("plots", plots_fp, save_plots(rd.path, traj, doc, formats, args.dpi))
    files = [str(rd.path / f) for part in rd.parts.values() for f in part["files"]]
    if args.json:
        print(json.dumps({**doc, "out_dir": str(rd.path), "files": files, "resumed": rd.resumed}, indent=2))
    else:
        if doc["status"] == "diverged":
            d = doc["diverged"][0]
            print(f"\nDIVERGED: seed {d['seed']}: {d['reason']} at step {d['step']} (t = {d['t']:.4f} s)")
        print("\nwrote " + ", ".join(files))
    return 0 if doc["status"] == "ok" else 1
