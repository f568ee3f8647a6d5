"""``jaxforce map``: the oracle map over the tissue box (per-point tuning vs the robust set vs the defaults).

Examples::

    jaxforce map --lhs 1024 --budget 12 --out tuning/results/tissue_box/map     # the shipped map (all four)
    jaxforce map --grid 16x16 --nu 1.5 --controller proposed --out runs/map-grid
    jaxforce map --replot --out tuning/results/tissue_box/map                     # redraw map.png, map.md

The default --out is the shipped map's folder, tuning/results/tissue_box/map. A folder that holds another
study's map (design, budget, controllers, robust set) is refused unless --force; a rerun of the same study
continues it, reusing the sweeps and every controller an interrupted run finished (OUT/parts/).

The CLI parses arguments and calls :mod:`tuning.tissue.mapping`; it holds no logic.
"""

from __future__ import annotations

import argparse
import math
import sys

HELP = "oracle map: tune every tissue point's own gains, compare with the robust set and the defaults"

OUT = "tuning/results/tissue_box/map"
"""The default --out: the shipped 1024-point map."""

DEFAULTS = {"nu": 1.5, "robust": "best", "budget": 12, "seed": 4242, "freq": 0.5, "duration": 5.0,
            "too_large": "shrink"}
"""Defaults of the design and tuning flags (``None`` in the parser, so that a given flag can be told apart)."""

DESIGN_FLAGS = {"lhs": "--lhs", "grid": "--grid", "nu": "--nu", "controllers": "--controller", "robust": "--robust",
                "budget": "--budget", "seed": "--seed", "freq": "--freq", "duration": "--duration",
                "memory_limit": "--memory-limit", "too_large": "--too-large", "force": "--force"}
"""The flags of a map run, which --replot (no run) refuses."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lhs", type=int, default=None, metavar="N", help="N Latin-hypercube points over the whole box")
    g.add_argument("--grid", default=None, metavar="NLAMxNAHC",
                   help="grid over lambda (log) x a_hc at one nu (default 8x8)")
    p.add_argument("--nu", type=float, default=None, help="nu of a grid design (default 1.5; not with --lhs)")
    p.add_argument("--controller", action="append", dest="controllers", default=None,
                   help="controller (repeat; default all four)")
    p.add_argument("--robust", default=None, choices=("best", "cmaes", "gradient"),
                   help="which set of the box tuning run is 'the robust set' and the oracle's start: the "
                        "recommended certified one (best_params.json, default), the CMA-ES baseline's or the gradient tuner's")
    p.add_argument("--budget", type=int, default=None, help="gradient iterations per point (default 12)")
    p.add_argument("--seed", type=int, default=None,
                   help="sampler and evaluation noise seed (default 4242; the oracle trains on seed + 1)")
    p.add_argument("--freq", type=float, default=None, help="reference frequency, Hz (default 0.5)")
    p.add_argument("--duration", type=float, default=None, help="simulated time per run, s (default 5)")
    p.add_argument("--memory-limit", type=float, default=None,
                   help="bytes one batched tuning call may use, > 0 (default: half the available memory)")
    p.add_argument("--too-large", choices=("shrink", "refuse"), default=None,
                   help="a design that does not fit memory: tune it in chunks (default) or refuse")
    p.add_argument("--out", default=OUT,
                   help=f"output folder (map.json, map.md, map.png, run.json, parts/); default {OUT}, the shipped "
                        "1024-point map, which only its own study (the first example) may rewrite")
    p.add_argument("--force", action="store_true",
                   help="overwrite an output folder that holds another study's map (its recorded files are deleted "
                        "first), or recompute the same study's from scratch")
    p.add_argument("--replot", action="store_true", help="only redraw OUT/map.png and rewrite OUT/map.md from OUT/map.json "
                   "(no simulation; takes no design or tuning flag)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _grid(text: str) -> tuple[int, int]:
    from jaxforce import ParameterError

    try:
        a, b = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ParameterError(f"--grid = {text!r}; allowed: NLAMxNAHC with integers in [1, 4096], e.g. 16x16") from None
    return a, b


def check_flags(args) -> None:
    """Flag combinations and values no design check sees (``--lhs 0`` would fall back to the grid); fills in
    the defaults. Raises ParameterError."""
    from jaxforce import ParameterError

    values = {flag: getattr(args, dest) for dest, flag in DESIGN_FLAGS.items()}
    given = [flag for flag, v in values.items() if v is not None and v is not False]  # --seed 0 is given
    if args.replot and given:
        raise ParameterError(f"--replot redraws the map in --out and takes no design or tuning flag: {' '.join(given)} "
                             "given; allowed with --replot: --out, --quiet")
    if args.lhs is not None and args.nu is not None:
        raise ParameterError(f"--nu = {args.nu:g} with --lhs: an LHS design samples nu over the box; allowed: --nu "
                             "with --grid (or the default grid) only")
    for dest, v in DEFAULTS.items():
        if getattr(args, dest) is None:
            setattr(args, dest, v)
    for flag, v in (("--lhs", args.lhs), ("--budget", args.budget)):
        if v is not None and not 1 <= v <= 10**6:
            raise ParameterError(f"{flag} = {v} is outside the allowed range: an integer in [1, 1000000]")
    if args.memory_limit is not None and not (math.isfinite(args.memory_limit) and args.memory_limit > 0):
        raise ParameterError(f"--memory-limit = {args.memory_limit:g} is outside the allowed range: a finite number "
                             "of bytes > 0")


def _design(args, mapping):
    if args.lhs is not None:
        return mapping.MapDesign(kind="lhs", n=args.lhs, seed=args.seed, freq=args.freq, duration=args.duration)
    n_lam, n_a = _grid(args.grid or "8x8")
    return mapping.MapDesign(kind="grid", n_lam=n_lam, n_a_hc=n_a, nu=args.nu, seed=args.seed,
                             freq=args.freq, duration=args.duration)


def run(args) -> int:
    from jaxforce._xla.flags import apply, usable_cores

    check_flags(args)

    apply(n_devices=usable_cores())  # one XLA host device per core for the sweeps, before JAX starts
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxforce.validation import check_distinct

    from . import mapping

    if args.replot:
        for f in mapping.replot(args.out):
            print(f"wrote {f}")
        return 0
    design = _design(args, mapping)
    controllers = tuple(args.controllers or mapping.CONTROLLERS)
    check_distinct("--controller", controllers)
    kw = dict(budget=args.budget, robust_set=args.robust, memory_limit=args.memory_limit, too_large=args.too_large)
    plan = mapping.check_map(design, controllers, **kw)  # bad input, then the output folder, before anything compiles
    folder = mapping.open_folder(args.out, mapping.study(design, controllers, args.budget, args.robust),
                                 force=args.force)
    res = mapping.run_map(design, controllers, **kw, progress=not args.quiet, folder=folder, plan=plan)
    if folder.reused:
        print(f"jaxforce map: note: reused {', '.join(folder.reused)} from an earlier run in {folder.path}",
              file=sys.stderr)
    argv = getattr(args, "argv", ["python -m tuning.tissue.cli", *sys.argv[1:]])
    for p in mapping.write(res, folder.path, argv, folder=folder):
        print(f"wrote {p}")
    print(mapping.pass_table_md(res))
    return 0


if __name__ == "__main__":  # python -m tuning.tissue.cli ARGS: the same as jaxforce map ARGS
    import importlib

    _main = importlib.import_module("jaxforce.cli.main")

    _main.SUBCOMMANDS.setdefault("map", ("tuning.tissue.cli", HELP))
    sys.exit(_main.main(["map", *sys.argv[1:]]))
