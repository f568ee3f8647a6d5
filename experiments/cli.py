"""``jaxforce experiment {table1,table2,effort,robustness,figures,all}``: parsing only.

The numerical precision is set here (``--dtype``, default float64), before any
computation; the logic lives in :mod:`experiments.runner`.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", nargs="?", default="all",
                        help="table1, table2, effort, robustness, figures or all (default: all)")
    parser.add_argument("--out", default="experiments/results", help="output folder (default: experiments/results)")
    parser.add_argument("--seeds", type=int, default=8, help="noise seeds per case (default: 8)")
    parser.add_argument("--duration-scale", type=float, default=1.0,
                        help="multiply the paper's durations (10 s / 5 s); < 1 for quick checks")
    parser.add_argument("--params", action="append", default=[], metavar="[NAME=]FILE",
                        help="parameter file for one controller (repeatable); NAME= insists on that controller")
    parser.add_argument("--controllers", default=None,
                        help="comma-separated controllers (default: proposed,wo_smc,pid_dob,mfitsmc)")
    parser.add_argument("--dtype", default="float64", choices=("float32", "float64"))
    parser.add_argument("--world", default="default", help="world preset of the main comparison (default: default)")
    parser.add_argument("--force", action="store_true", help="recompute parts whose files already exist")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _load_params(specs: list[str]) -> tuple[dict, dict]:
    import jaxforce.io

    params, files = {}, {}
    for spec in specs:
        got, p, path = jaxforce.io.load_params_spec(spec)
        params[got], files[got] = p, path
    return params, files


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")

    from . import paper, runner

    ctrls = tuple(c.strip() for c in args.controllers.split(",") if c.strip()) if args.controllers else paper.CONTROLLERS
    params, files = _load_params(args.params)
    cfg = runner.Config(out=args.out, seeds=args.seeds, duration_scale=args.duration_scale, world=args.world,
                        controllers=ctrls, params=params, param_files=files, dtype=args.dtype, force=args.force)
    res = runner.run(cfg, args.experiment, progress=not args.no_progress)
    for part, st in res["parts"].items():
        print(f"{part}: {st}")
    if res["report"]:
        print(f"report: {res['report']}")
    print(f"elapsed: {res['elapsed_s']:.1f} s")
    return 0
