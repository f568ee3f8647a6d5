"""``jaxforce experiment {table1,table2,effort,robustness,figures,all}``: parsing only.

Examples:

    jaxforce experiment all                                  # the paper's experiments: experiments/results
    jaxforce experiment all --tuned                          # and with the tuned sets, side by side
    jaxforce experiment table1 --seeds 2 --duration-scale 0.2 --out runs/quick   # a quick check

The numerical precision is set here (``--dtype``, default float64), before any
computation; the logic lives in :mod:`experiments.runner`.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", nargs="?", default="all",
                        help="table1, table2, effort, robustness, figures or all (default: all)")
    parser.add_argument("--out", default="experiments/results", help="output folder (default: experiments/results)")
    parser.add_argument("--seeds", type=int, default=8, help="noise seeds per case, 1-1024 (default: 8)")
    parser.add_argument("--duration-scale", type=float, default=1.0,
                        help="multiply the paper's durations (10 s / 5 s), in [0.001, 10]; < 1 for quick checks")
    parser.add_argument("--params", action="append", default=[], metavar="[NAME=]FILE",
                        help="parameter file for one controller (repeatable); NAME= insists on that controller")
    parser.add_argument("--controllers", default=None,
                        help="comma-separated controllers (default: pid_dob,mfitsmc,wo_smc,proposed)")
    parser.add_argument("--tuned", action="store_true",
                        help="also run every part with the tuned gain sets of --tuned-dir and compare them with "
                             "the defaults in REPORT.md (results in OUT/tuned-<dir name>)")
    parser.add_argument("--tuned-dir", action="append", default=None, metavar="DIR",
                        help="folder of <controller>/best_params.json (repeatable; default with --tuned: "
                             "tuning/results/tissue_box and tuning/results/nominal, the box and nominal-world sets)")
    parser.add_argument("--dtype", default="float64", choices=("float32", "float64"),
                        help="numerical precision of the simulations (default: float64)")
    parser.add_argument("--world", default="default", help="world preset of the main comparison (default: default)")
    parser.add_argument("--format", default="png", metavar="FMT[,FMT]",
                        help="figure formats, comma-separated from png,pdf,svg (default: png)")
    parser.add_argument("--dpi", type=int, default=100, help="figure resolution, 20-1200 dots per inch (default: 100)")
    parser.add_argument("--force", action="store_true", help="recompute parts even if their files match the config")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _load_params(specs: list[str]) -> tuple[dict, dict]:
    import jaxforce.io

    params, files = {}, {}
    for spec in specs:
        got, p, path = jaxforce.io.load_params_spec(spec)
        if got in files:
            raise jaxforce.ParameterError(f"--params: controller {got!r} has two parameter files, {files[got]!r} "
                                          f"and {path!r}; allowed: one per controller")
        try:  # before anything runs, naming the file (the experiments never run unstable gains)
            jaxforce.controller(got).check(p)
        except jaxforce.ParameterError as exc:
            raise jaxforce.ParameterError(f"--params {path!r}: {str(exc).split('; pass allow_unstable')[0]}") from None
        params[got], files[got] = p, path
    return params, files


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")

    import jaxforce as jf
    from jaxforce.validation import check_distinct

    from . import paper, runner, tuned

    if args.tuned_dir is not None and not args.tuned:
        raise jf.ParameterError(f"--tuned-dir = {args.tuned_dir[0]!r} was given without --tuned; add --tuned to run "
                                "the tuned comparison")
    if args.tuned and args.params:
        raise jf.ParameterError(f"--params = {args.params!r} and --tuned were both given; --tuned uses the defaults "
                                "and the tuned sets of --tuned-dir only")
    ctrls = tuple(c.strip() for c in args.controllers.split(",") if c.strip()) if args.controllers else paper.CONTROLLERS
    check_distinct("--controllers", ctrls)
    params, files = _load_params(args.params)
    cfg = runner.Config(out=args.out, seeds=args.seeds, duration_scale=args.duration_scale, world=args.world,
                        controllers=ctrls, params=params, param_files=files, dtype=args.dtype, force=args.force,
                        dpi=args.dpi, formats=tuple(f.strip() for f in args.format.split(",") if f.strip()))
    if args.tuned:
        res = runner.run_tuned(cfg, args.tuned_dir or tuned.DEFAULT_DIRS, args.experiment,
                               progress=not args.no_progress)
        _print(res["defaults"], "defaults")
        for name, r in res["tuned"].items():
            _print(r, f"tuned ({res['tuned_out'][name]})")
        for path in res["tuned_reports"].values():
            print(f"tuned report: {path}")
    else:
        res = runner.run(cfg, args.experiment, progress=not args.no_progress)
        _print(res, "")
    if res["report"]:
        print(f"report: {res['report']}")
    return 0


def _print(res: dict, label: str) -> None:
    from .runner import STATUS

    head = f"[{label}] " if label else ""
    for part, st in res["parts"].items():
        print(f"{head}{part}: {STATUS[st]}")
    print(f"{head}elapsed: {res['elapsed_s']:.1f} s")
