"""``jaxforce export``: tuned gains for a hardware controller, as JSON, YAML or a C header.

Examples::

    jaxforce export --params runs/tune/best_params.json --format c-header --out jf_gains.h
    jaxforce export --params best_params.json --format yaml

Every parameter comes with its unit and the paper's equation; the output
names the schema and jaxforce versions, the controller, Ts and the source.
An existing --out with other content is kept unless --force.

Only certified gains are exported: gains that fail the controller's static check
(Property 1), or any verdict of the tuner's certificate on the nominal world the
file was tuned for (Property 1, Lyapunov solution, sampled-loop radius < 1), or
that the file itself marks certified: false, are refused (exit 2, one line naming
what fails) unless --allow-unstable. With --allow-unstable they are written with
a warning in the file (a comment in the C header and YAML; certified: false and
a note in JSON) and on stderr.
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
                   help="export gains that fail the stability certificate (Property 1, Lyapunov, sampled-loop "
                        "radius on the nominal world) or that the file marks certified: false; the output then "
                        "carries a warning")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import jax

    jax.config.update("jax_enable_x64", True)  # the certificate is evaluated in float64, as the tuner's
    from ..export import certificate_problems, export, warning_text
    from ..io import atomic_write_text, read_params_file
    from ..validation import ParameterError

    from ..controllers import controller

    out = None if args.out is None else Path(args.out)
    if out is not None:  # the cheap checks of --out before the certificate is computed
        if out.is_dir():
            raise ParameterError(f"--out {str(out)!r} is a folder; give a file name")
        folder = out.parent
        if not folder.is_dir():
            what = "is a file" if folder.exists() else "does not exist"
            raise ParameterError(f"--out {str(out)!r}: its folder {str(folder)!r} {what}; allowed: a file in an "
                                 "existing folder")
    pf = read_params_file(args.params, expect=args.controller)
    ctrl = controller(pf.controller)
    if not args.allow_unstable:  # gains `simulate` refuses must not reach a hardware controller unremarked
        ctrl.check(pf.params)
    problems = certificate_problems(pf, ctrl)
    if problems and not args.allow_unstable:
        raise ParameterError(f"parameter file {str(pf.path)!r} is not certified for hardware: "
                             f"{'; '.join(problems)}; use --allow-unstable to export it anyway (with a warning)")
    text = export(pf, args.format, problems)
    if problems:
        print("jaxforce export: " + " ".join(warning_text(problems).split()), file=sys.stderr)
    if out is None:
        sys.stdout.write(text)
        return 0
    if out.exists() and not args.force and out.read_text(errors="replace") != text:
        raise ParameterError(f"--out {str(out)!r} exists with other content; use --force to overwrite it")
    try:
        atomic_write_text(out, text)
    except OSError as exc:
        raise ParameterError(f"--out {str(out)!r} cannot be written: {exc.strerror or exc}") from None
    print(f"wrote {out}", file=sys.stderr)
    return 0
