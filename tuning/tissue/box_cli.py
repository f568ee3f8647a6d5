"""``jaxforce box``: pass rates of the shipped defaults and the robust box sets on an LHS of the tissue box.

    jaxforce box                                  # 2048 points, seed 2026, 0.5 and 1 Hz, 5 s, default world
    jaxforce box --controller proposed --params my_gains.json --out runs/box-mine   # your set beside the shipped ones
    python -m tuning.tissue.box_cli --n 256 --out /tmp/box       # the same, without the jaxforce entry point

Writes ``summary.json`` (pass rates, status classes, commands, manifest) and ``summary.md``. The CLI
parses arguments and calls :mod:`tuning.tissue.summary`; it holds no logic.
"""

from __future__ import annotations

import argparse
import sys

HELP = "tissue-box pass rates of the defaults and the robust box sets (summary.json/.md)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n", type=int, default=2048, help="LHS points (default 2048)")
    p.add_argument("--seed", type=int, default=2026, help="sampler and noise seed (default 2026)")
    p.add_argument("--freq", type=float, action="append", dest="freqs", default=None,
                   help="reference frequency, Hz (repeat; default 0.5 and 1)")
    p.add_argument("--duration", type=float, default=5.0, help="simulated time per run, s (default 5)")
    p.add_argument("--world", default="default", help="world preset (default: default)")
    p.add_argument("--offset", "--preload", type=float, default=0.0, dest="offset", metavar="F_PRE",
                   help="reference offset (preload), N, in [0, 0.02) (default 0, the paper's reference; "
                        "docs/tissue-box.md: the misses sit at its 0 N troughs)")
    p.add_argument("--controller", action="append", dest="controllers", default=None,
                   help="controller (repeat; default all four)")
    p.add_argument("--params", action="append", dest="params_files", default=None, metavar="[NAME=]FILE",
                   help="a parameter file of yours (JSON/TOML, e.g. a tune run's best_params.json), evaluated "
                        "alike as the set `params` (repeat: one file per controller)")
    p.add_argument("--out", default=None, help="output folder (default tuning/results/tissue_box, the headline; "
                   "with a preload runs/box-preload, with --params runs/box-params, so the headline's summary "
                   "is not replaced)")
    p.add_argument("--sweeps", default=None, metavar="DIR",
                   help="keep each sweep's chunks in DIR/<freq>_<set>/ (a rerun reuses them; default: memory only)")
    p.add_argument("--force", action="store_true",
                   help="replace a summary.json of another study (sample, frequencies, controllers) in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    from jaxforce._xla.flags import apply, usable_cores

    apply(n_devices=usable_cores())  # one XLA host device per core for the sweeps, before JAX starts
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxforce import ParameterError
    from jaxforce.validation import check_distinct
    from jaxforce.sweep import params_files_from_paths

    from . import summary
    from .box import BoxSample

    sample = BoxSample(n=args.n, seed=args.seed, duration=args.duration, world=args.world, offset=args.offset)
    freqs, controllers = tuple(args.freqs or (0.5, 1.0)), tuple(args.controllers or summary.CONTROLLERS)
    check_distinct("--freq", freqs)
    check_distinct("--controller", controllers)
    params = dict(params_files_from_paths(args.params_files)) if args.params_files else None
    if args.params_files and len(params) < len(args.params_files):
        raise ParameterError(f"--params {' '.join(args.params_files)}: two files of one controller; "
                             "allowed: one file per controller")
    # RESULTS: the headline folder, which a preloaded or --params study never replaces by default
    out = args.out or ("runs/box-preload" if args.offset else "runs/box-params" if params else summary.RESULTS)
    summary.check_study(sample, freqs, controllers, params)  # before anything is simulated or written
    summary.check_out(out, summary.identity(sample, freqs, controllers, params), force=args.force)
    s = summary.box_summary(sample, freqs, controllers, progress=not args.quiet, sweeps_dir=args.sweeps,
                            params=params)
    argv = getattr(args, "argv", ["python -m tuning.tissue.box_cli", *sys.argv[1:]])
    for p in summary.write(s, out, argv):
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":  # `python -m tuning.tissue.box_cli`: the registered `jaxforce box`
    import importlib

    _main = importlib.import_module("jaxforce.cli.main")

    _main.SUBCOMMANDS.setdefault("box", ("tuning.tissue.box_cli", HELP))
    sys.exit(_main.main(["box", *sys.argv[1:]]))
