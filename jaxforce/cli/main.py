"""Command-line interface: ``jaxforce {simulate,experiment,tune,sweep,bench}``.

The CLI parses arguments and calls library functions; it holds no logic.
Each subcommand lives in its own module exposing ``add_arguments(parser)``
and ``run(args) -> int``; they are imported only when used.
"""

from __future__ import annotations

import argparse
import importlib
import sys

SUBCOMMANDS = {
    "simulate": ("jaxforce.cli.simulate", "simulate one closed-loop run, print metrics, write results and a plot"),
    "experiment": ("experiments.cli", "reproduce the paper's experiments (Tables I-II, effort, Figs. 6-13)"),
    "tune": ("tuning.cli", "tune controller gains by gradient descent through the simulator"),
    "sweep": ("jaxforce.cli.sweep", "batch robustness sweep over world and controller parameters"),
    "bench": ("experiments.bench.cli", "benchmark jaxforce against a compiled reference implementation"),
}


def main(argv: list[str] | None = None) -> int:
    from .._xla.flags import apply

    # Before any JAX computation: compile each scalar closed loop into one CPU kernel
    # (see jaxforce/xla_env.py; JAXFORCE_FAST_CPU_LOOPS=0 turns it off).
    apply(fast=True)
    parser = argparse.ArgumentParser(prog="jaxforce", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    argv = sys.argv[1:] if argv is None else argv
    wanted = next((a for a in argv if not a.startswith("-")), None)
    modules = {}
    for name, (mod, help_) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == wanted:
            modules[name] = importlib.import_module(mod)
            modules[name].add_arguments(p)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    from ..validation import ParameterError

    try:
        return int(modules[args.command].run(args) or 0)
    except ParameterError as exc:
        print(f"jaxforce {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jaxforce {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
