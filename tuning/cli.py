"""``jaxforce tune``: tune controller gains by gradient descent through the simulator.

    jaxforce tune --config tuning/configs/robust_membranes.toml [--out DIR] [--resume]
    jaxforce tune --config tuning/configs/tiny.toml --check-grad
    jaxforce tune --config ... --iterations 20 --lr 0.05 --dtype float32 --no-baseline
    jaxforce tune --config tuning/configs/tissue_box_proposed.toml --certify my_gains.json   # certify only

The CLI parses arguments and calls :mod:`tuning.pipeline`; it holds no logic.
"""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="TOML config (tuning/configs/*.toml)")
    p.add_argument("--out", default=None, help="output folder (default: the config's output.dir)")
    p.add_argument("--resume", action="store_true",
                   help="continue from OUT/checkpoint.npz (same config only; an error when there is none)")
    p.add_argument("--force", action="store_true",
                   help="overwrite an output folder that holds another run (its recorded files are deleted first)")
    p.add_argument("--check-grad", action="store_true", help="only compare autodiff with finite differences")
    p.add_argument("--dtype", choices=("float32", "float64"), default=None, help="override the config's dtype")
    p.add_argument("--seed", type=int, default=None,
                   help="run seed (integer >= 0): minibatches, sensor-noise stream, smoothing offsets and the "
                        "baseline's sampling; overrides the config's seed")
    p.add_argument("--iterations", type=int, default=None,
                   help="gradient steps (integer > 0); overrides optimizer.iterations")
    p.add_argument("--lr", type=float, default=None,
                   help="peak Adam learning rate in z (> 0; 0.05 = a 5 %% relative change of a log-space gain); "
                        "overrides optimizer.lr")
    p.add_argument("--batch-size", type=int, default=None,
                   help="training scenarios per step (integer >= 0; 0 = all); overrides optimizer.batch_size")
    p.add_argument("--estimator", default=None,
                   help="gradient estimator: auto (the default: pathwise, or zero_order with a trust region where the "
                        "start's pathwise derivatives are over 100x the objective), pathwise, smoothing, alpha_order, "
                        "zero_order, trimmed or windowed; overrides optimizer.estimator")
    p.add_argument("--guard-scale", type=float, default=None, metavar="G",
                   help="start and largest step of the guard's trust region, in units of Adam's step (>= 1; "
                        "needs optimizer.guard); overrides optimizer.guard_scale")
    p.add_argument("--per-scenario", default=None, metavar="AXIS", choices=("membrane",),
                   help="tune one gain set per training membrane, all at once (vmapped); writes "
                        "per_scenario.json/.md and params_<i>.json")
    p.add_argument("--certify", action="append", default=None, metavar="FILE",
                   help="tune nothing: certify this parameter file (repeatable) on the config's training and "
                        "held-out worlds, as a tuning run certifies its points; writes certify.json/.md to --out "
                        "(default runs/certify)")
    p.add_argument("--no-baseline", action="store_true", help="skip the derivative-free baseline")
    p.add_argument("--no-grad-check", action="store_true",
                   help="skip the report's autodiff-vs-finite-difference check (it compiles the objective again)")
    p.add_argument("--stop-after", type=int, default=None,
                   help="stop after this many steps of this invocation (checkpointed; continue with --resume)")
    p.add_argument("--grad-cost-ratio", type=float, default=None,
                   help="measured gradient/forward cost (from python -m tuning.bench), quoted in the report")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary (JSON) on stdout; the "
                   "human-readable lines go to stderr")


def _overrides(args) -> dict:
    o: dict = {}
    if args.dtype:
        o["dtype"] = args.dtype
    if args.seed is not None:
        o["seed"] = args.seed
    opt = {k: v for k, v in (("iterations", args.iterations), ("lr", args.lr), ("batch_size", args.batch_size),
                             ("estimator", getattr(args, "estimator", None)),
                             ("guard_scale", getattr(args, "guard_scale", None))) if v is not None}
    if opt:
        o["optimizer"] = opt
    if getattr(args, "no_baseline", False):  # no baseline: its budget is not checked either
        o["baseline"] = {"method": "none"}
    return o


def check_flags(args) -> None:
    """The flags no config check sees: ranges and combinations (ParameterError, before anything is read)."""
    import math

    from jaxforce import ParameterError

    if args.stop_after is not None and args.stop_after < 0:
        raise ParameterError(f"--stop-after = {args.stop_after} is outside the allowed range: an integer >= 0 "
                             "(0: write the start point's checkpoint and stop)")
    r = args.grad_cost_ratio
    if r is not None and not (math.isfinite(r) and r > 0):
        raise ParameterError(f"--grad-cost-ratio = {r:g} is outside the allowed range (0, inf)")
    if args.check_grad:
        extra = [f for f, on in (("--resume", args.resume), ("--force", args.force), ("--per-scenario", args.per_scenario),
                                 ("--stop-after", args.stop_after is not None),
                                 ("--certify", getattr(args, "certify", None))) if on]
        if extra:
            raise ParameterError(f"--check-grad only compares autodiff with finite differences and writes no run; "
                                 f"drop {', '.join(extra)}")
    if getattr(args, "certify", None):
        extra = [f for f, on in (("--resume", args.resume), ("--per-scenario", args.per_scenario),
                                 ("--stop-after", args.stop_after is not None)) if on]
        if extra:
            raise ParameterError(f"--certify only certifies the files it is given and tunes nothing; drop "
                                 f"{', '.join(extra)}")


def run(args) -> int:
    from . import config

    check_flags(args)
    # every check, before any compile; --per-scenario and --check-grad run no baseline, so its budget is not checked
    certify = getattr(args, "certify", None)
    cfg = config.load(args.config, _overrides(args), baseline=not (args.per_scenario or args.check_grad or certify))
    if certify:
        from . import certify_files as cf

        cf.load_files(cfg, certify)  # every file read and checked before anything compiles
    import jax

    jax.config.update("jax_enable_x64", cfg.dtype == "float64")
    from . import gradcheck, pipeline, report

    if certify:
        res = cf.certify_files(cfg, certify, args.out or "runs/certify", force=args.force)
        for line in cf.lines(res):
            print(line)
        print(json.dumps({"out": str(args.out or "runs/certify"),
                          "certified": {f: r["certified"] for f, r in res["files"].items()}}))
        return 0

    if args.check_grad:
        if cfg.dtype != "float64":
            from jaxforce import ParameterError

            raise ParameterError("--check-grad needs float64 (--dtype float64)")
        res = pipeline.check_grad(cfg)
        for name, r in res.items():
            print(f"[{name}]")
            print(gradcheck.table(r))
        return 0 if res["exact"]["ok"] else 1
    if args.per_scenario:
        if args.resume or args.stop_after is not None:
            from jaxforce import ParameterError

            raise ParameterError("--per-scenario does not support --resume/--stop-after; allowed: a whole run")
        rep = pipeline.run_per_scenario(cfg, args.out, by=args.per_scenario, progress=not args.quiet,
                                        force=args.force)
        for i, r in enumerate(rep["rows"]):
            print(f"{i:>3} {r['membrane'][:40]:<40} train {r['train_start']:.4g} -> {r['train_tuned']:.4g}  "
                  f"held-out {r['heldout_start']:.4g} -> {r['heldout_tuned']:.4g}  certified {r['certified']}")
        print(json.dumps({"out": str(args.out or cfg.out_dir), "total_s": round(rep["timing_s"], 1)}))
        return 0
    ratio = args.grad_cost_ratio
    if ratio is None:
        ratio = pipeline.measured_grad_cost_ratio(method=pipeline.tuner_gradient_method(cfg))
    rep = pipeline.run_config(cfg, args.out, resume=args.resume, force=args.force, progress=not args.quiet,
                              baseline=not args.no_baseline, grad_check=not args.no_grad_check,
                              stop_after=args.stop_after,
                              grad_cost_ratio=ratio)
    if rep is None:
        print("stopped early; checkpoint written (continue with --resume)")
        return 0
    c = rep["certification"]
    log = sys.stderr if args.json else sys.stdout
    for line in report.console_lines(rep):
        print(line, file=log)
    print(f"recommended (best_params.json): {rep['recommended']}", file=log)
    if (rep.get("gradient_spikes") or {}).get("hint"):
        print(rep["gradient_spikes"]["hint"], file=log)
    if rep.get("comparison"):
        print(rep["comparison"]["verdict"], file=log)
    out = str(args.out or cfg.out_dir)
    if args.json:
        summary = {"out": out, "recommended": rep["recommended"], "picked": rep.get("picked"),
                   "total_s": round(rep["timing"]["total_s"], 1),
                   "points": {w: {"certified": c[w].get("certified"), "passes": c[w].get("passes"),
                                  "sets": {n: {"loss": v["loss"], "worst_radius": v["radius"]["max"],
                                               "rmse_mean": v["spread"]["rmse"]["mean"],
                                               "maxae_mean": v["spread"]["maxae"]["mean"],
                                               "not_ok": v["spread"]["not_ok"]} for n, v in c[w]["sets"].items()}}
                              for w in c},
                   "verdict": (rep.get("comparison") or {}).get("verdict")}
        print(json.dumps(summary, indent=2))
    else:
        print(json.dumps({"out": out, "total_s": round(rep["timing"]["total_s"], 1)}))
    return 0
