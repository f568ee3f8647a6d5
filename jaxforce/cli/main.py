"""Command-line interface: ``jaxforce {simulate,export,experiment,tune,sweep,box,map,bench}``.

The CLI parses arguments and calls library functions; it holds no logic.
Each subcommand lives in its own module exposing ``add_arguments(parser)``
and ``run(args) -> int``; they are imported only when used.

Exit codes (docs/cli.md): 0 success; 1 the run finished but its result is a
failure (a diverged simulation, a failed check); 2 bad input (one line on
stderr naming the field, the value and what is allowed; nothing computed or
written); 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import textwrap

from ..validation import guarded  # noqa: F401  (re-exported: every entry point's contract)

SUBCOMMANDS = {
    "simulate": ("jaxforce.cli.simulate", "simulate one closed-loop run, print metrics, write results and figures"),
    "export": ("jaxforce.cli.export", "write tuned gains for a hardware controller (JSON, YAML or a C header)"),
    "experiment": ("experiments.cli", "reproduce the paper's experiments (Tables I-II, effort, Figs. 6-13)"),
    "tune": ("tuning.cli", "tune controller gains by gradient descent through the simulator"),
    "sweep": ("jaxforce.cli.sweep", "batch robustness sweep over world and controller parameters"),
    "map": ("tuning.tissue.cli", "oracle map: tune every tissue point's own gains, compare with the robust set and the defaults"),
    "box": ("tuning.tissue.box_cli", "tissue-box pass rates of the defaults and the robust box sets"),
    "bench": ("experiments.bench.cli", "benchmark jaxforce against a compiled reference implementation"),
}

DESCRIPTION = ("jaxforce: differentiable simulation and tuning of learning-based force control "
               "(ultrasonic-motor needle on Hunt-Crossley tissue)")


def plain(text: str) -> str:
    """Docstring markup (reST roles, ``literals``, `refs`, ``::``) turned into plain text for ``--help``."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text)
    text = text.replace("``", "")
    text = re.sub(r"`([^`]+)`", r"\1", text)
    return re.sub(r"::(\s*\n)", r":\1", text)


class PlainHelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the line breaks of descriptions and examples, removes docstring markup from all help text."""

    def _format_text(self, text: str) -> str:
        return super()._format_text(plain(text))

    def _expand_help(self, action) -> str:
        return plain(super()._expand_help(action))


def _parser(wanted: str | None) -> tuple[argparse.ArgumentParser, dict]:
    from .._version import __version__
    from ..validation import Parser  # usage errors in one line, exit code 2

    parser = Parser(prog="jaxforce", description=DESCRIPTION, formatter_class=PlainHelpFormatter,
                    epilog="Exit codes: 0 ok, 1 the result is a failure (e.g. diverged), 2 bad input, "
                           "130 interrupted. See docs/cli.md.")
    parser.add_argument("--version", action="version", version=f"jaxforce {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    modules = {}
    for name, (mod, help_) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_, formatter_class=PlainHelpFormatter)
        if name == wanted:
            modules[name] = importlib.import_module(mod)
            doc = (modules[name].__doc__ or "").split("\n", 1)
            rest = textwrap.dedent(doc[1]).strip("\n") if len(doc) > 1 else ""  # examples keep their indent
            p.epilog = rest if rest.strip() else None
            modules[name].add_arguments(p)
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    from .._xla.flags import apply

    # Before any JAX computation: compile each scalar closed loop into one CPU kernel
    # (see jaxforce/_xla/flags.py; JAXFORCE_FAST_CPU_LOOPS=0 turns it off).
    apply(fast=True)
    argv = sys.argv[1:] if argv is None else list(argv)
    wanted = next((a for a in argv if not a.startswith("-")), None)
    parser, modules = _parser(wanted)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors: argparse already printed
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return 2
    args.argv = ["jaxforce", *argv]  # for the run manifests
    return guarded(f"jaxforce {args.command}", lambda: modules[args.command].run(args))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
