"""``jaxforce map``: the oracle map over the tissue box (per-point tuning vs the robust set vs the defaults).

    jaxforce map --lhs 256 --budget 12 --out tuning/results/tissue_box/map
    jaxforce map --grid 16x16 --nu 1.5 --out tuning/results/tissue_box/map_grid
    python -m tuning.tissue.cli --grid 4x4 --budget 4 --out /tmp/map      # until `map` is registered

The CLI parses arguments and calls :mod:`tuning.tissue.mapping`; it holds no logic.
"""

from __future__ import annotations

import argparse
import sys

HELP = "oracle map: tune every tissue point's own gains, compare with the robust set and the defaults"


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lhs", type=int, default=None, metavar="N", help="N Latin-hypercube points over the whole box")
    g.add_argument("--grid", default=None, metavar="NLAMxNAHC",
                   help="grid over lambda (log) x a_hc at one nu (default 8x8)")
    p.add_argument("--nu", type=float, default=1.5, help="nu of a grid design (default 1.5)")
    p.add_argument("--controller", action="append", dest="controllers", default=None,
                   help="controller (repeat; default all four)")
    p.add_argument("--robust", default="best", choices=("best", "cmaes", "gradient"),
                   help="which set of the box tuning run is 'the robust set' and the oracle's start: the "
                        "recommended certified one (best_params.json, default), the CMA-ES baseline's or the gradient tuner's")
    p.add_argument("--budget", type=int, default=12, help="gradient iterations per point (default 12)")
    p.add_argument("--seed", type=int, default=4242,
                   help="sampler and evaluation noise seed (default 4242; the oracle trains on seed + 1)")
    p.add_argument("--freq", type=float, default=0.5, help="reference frequency, Hz (default 0.5)")
    p.add_argument("--duration", type=float, default=5.0, help="simulated time per run, s (default 5)")
    p.add_argument("--memory-limit", type=float, default=None, help="bytes one batched tuning call may use")
    p.add_argument("--too-large", choices=("shrink", "refuse"), default="shrink",
                   help="a design that does not fit memory: tune it in chunks (default) or refuse")
    p.add_argument("--out", default="tuning/results/tissue_box/map", help="output folder")
    p.add_argument("--replot", action="store_true", help="only redraw OUT/map.png and rewrite OUT/map.md from OUT/map.json "
                   "(no simulation)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _grid(text: str) -> tuple[int, int]:
    from jaxforce import ParameterError

    try:
        a, b = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ParameterError(f"--grid = {text!r}; allowed: NLAMxNAHC with integers in [1, 4096], e.g. 16x16") from None
    return a, b


def check_flags(args) -> None:
    """Counts no design check sees as given (``--lhs 0`` would fall back to the grid): ParameterError."""
    from jaxforce import ParameterError

    for flag, v in (("--lhs", args.lhs), ("--budget", args.budget)):
        if v is not None and not 1 <= v <= 10**6:
            raise ParameterError(f"{flag} = {v} is outside the allowed range: an integer in [1, 1000000]")


def run(args) -> int:
    from jaxforce._xla.flags import apply, usable_cores

    check_flags(args)

    apply(n_devices=usable_cores())  # one XLA host device per core for the sweeps, before JAX starts
    import jax

    jax.config.update("jax_enable_x64", True)
    from . import mapping

    if args.replot:
        for f in mapping.replot(args.out):
            print(f"wrote {f}")
        return 0
    if args.lhs is not None:
        design = mapping.MapDesign(kind="lhs", n=args.lhs, seed=args.seed, freq=args.freq, duration=args.duration)
    else:
        n_lam, n_a = _grid(args.grid or "8x8")
        design = mapping.MapDesign(kind="grid", n_lam=n_lam, n_a_hc=n_a, nu=args.nu, seed=args.seed,
                                   freq=args.freq, duration=args.duration)
    res = mapping.run_map(design, tuple(args.controllers or mapping.CONTROLLERS), budget=args.budget,
                          robust_set=args.robust,
                          memory_limit=args.memory_limit, too_large=args.too_large, progress=not args.quiet)
    for p in mapping.write(res, args.out, getattr(args, "argv", ["python -m tuning.tissue.cli", *sys.argv[1:]])):
        print(f"wrote {p}")
    print(mapping.pass_table_md(res))
    return 0


if __name__ == "__main__":  # until the lead registers `map` in jaxforce/cli/main.py
    import importlib

    _main = importlib.import_module("jaxforce.cli.main")

    _main.SUBCOMMANDS.setdefault("map", ("tuning.tissue.cli", HELP))
    sys.exit(_main.main(["map", *sys.argv[1:]]))
