"""``jaxforce export``: tuned gains for a hardware controller, as JSON, YAML or a C header.

Examples::

    jaxforce export --params runs/tune/best_params.json --format c-header --out jf_gains.h
    jaxforce export --params best_params.json --format yaml

Every parameter comes with its unit and the paper's equation; the output
names the schema and jaxforce versions, the controller, Ts and the source.
An existing --out with other content is kept unless --force; gains that fail
the controller's static check (Property 1) are refused unless --allow-unstable.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..export import FORMATS

    p.add_argument("--params", required=True, metavar="FILE", help="parameter file (JSON/TOML), e.g. "
                   "best_params.json from jaxforce tune")
    p.add_argument("--format", default="json", choices=FORMATS, help="output format (default: json)")
    p.add_argument("--controller", default=None, help="refuse a file for another controller than this one")
    p.add_argument("--out", default=None, metavar="FILE", help="file to write (default: print on stdout)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out whose content differs")
    p.add_argument("--allow-unstable", action="store_true",
                   help="export gains that fail the controller's static check (Property 1, Hurwitz)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..export import export
    from ..io import atomic_write_text, read_params_file
    from ..validation import ParameterError

    from ..controllers import controller

    pf = read_params_file(args.params, expect=args.controller)
    if not args.allow_unstable:  # gains `simulate` refuses must not reach a hardware controller unremarked
        controller(pf.controller).check(pf.params)
    text = export(pf, args.format)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    out = Path(args.out)
    if out.is_dir():
        raise ParameterError(f"--out {str(out)!r} is a folder; give a file name")
    if out.exists() and not args.force and out.read_text(errors="replace") != text:
        raise ParameterError(f"--out {str(out)!r} exists with other content; use --force to overwrite it")
    try:
        atomic_write_text(out, text)
    except OSError as exc:
        raise ParameterError(f"--out {str(out)!r} cannot be written: {exc.strerror or exc}") from None
    print(f"wrote {out}", file=sys.stderr)
    return 0
