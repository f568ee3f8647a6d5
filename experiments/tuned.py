"""The fair comparison's gain sets: one ``best_params.json`` per controller, tuned alike.

``jaxforce experiment all --tuned [--tuned-dir DIR ...]`` runs every part with
the shipped defaults (in ``--out``) and with the sets in each ``DIR`` (in
``--out/tuned-<DIR name>``), and writes the claims side by side.
The sets are made by the tissue-box tuning (issue 16): every controller with
the same tuner, scenarios and budget, robust over the box
(``tuning/results/tissue_box``) or on the nominal world (``tuning/results/nominal``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jaxforce as jf
import jaxforce.io
from tuning.shipped import locate
from tuning.tissue.oracle import RESULTS as DEFAULT_DIR
from tuning.tissue.summary import NOMINAL

DEFAULT_DIRS = (DEFAULT_DIR, NOMINAL)
"""The folders ``--tuned`` compares by default: robust over the box, and on the nominal world."""
SETS = {"tissue_box": "robust over the tissue box", "nominal": "on the nominal world"}
# How the files are made (stated in every error about a missing one).
PRODUCE = "jaxforce tune --config tuning/configs/{set}_{controller}.toml  (writes {dir}/{controller}/)"
PRODUCE_OTHER = ("jaxforce tune --config YOUR_CONFIG.toml --out {dir}/{controller} (the shipped sets' configs are "
                 "tuning/configs/tissue_box_<controller>.toml and nominal_<controller>.toml)")
SUMMARY = "summary.json"
PRODUCE_SUMMARY = ("jaxforce box (the box pass rates of the defaults and the shipped sets; for other sets, "
                   "jaxforce sweep --lhs 2048 --range membrane.lam=5e3:1e5:log --range membrane.a_hc=5:100 "
                   "--range membrane.nu=1.2:1.9 --duration 5 --freq 0.5 --params {dir}/<controller>/best_params.json)")


def produce(d: Path, controller: str) -> str:
    """The command that makes ``d/<controller>/best_params.json``: a shipped config where one exists."""
    if locate(f"tuning/configs/{d.name}_{controller}.toml").is_file():
        return PRODUCE.format(set=d.name, controller=controller, dir=d)
    return PRODUCE_OTHER.format(dir=d, controller=controller)


def params_path(tuned_dir: Path, controller: str) -> Path:
    return locate(Path(tuned_dir) / controller / "best_params.json")


def load_sets(tuned_dir: Path, controllers: tuple[str, ...]) -> tuple[dict[str, Any], dict[str, str]]:
    """``(controller -> params, controller -> file)`` for every controller, read from ``tuned_dir``.

    Raises:
      ParameterError: a missing file (named, with the command that produces
        it), or a file that is not a parameter file for that controller.
    """
    params, files = {}, {}
    d = locate(tuned_dir)
    if not d.is_dir():
        raise jf.ParameterError(f"tuned-dir = {str(d)!r} is not a folder; expected one holding "
                                f"<controller>/best_params.json for {list(controllers)}")
    missing = [n for n in controllers if not params_path(d, n).is_file()]
    if missing:
        name = missing[0]
        more = f" (also missing: {', '.join(missing[1:])})" if missing[1:] else ""
        raise jf.ParameterError(f"tuned gain set {str(params_path(d, name))!r} is missing (controller {name!r})"
                                f"{more}; produce it with: {produce(d, name)}")
    for name in controllers:
        p = params_path(d, name)
        _, params[name] = jaxforce.io.load_params(p, expect=name)
        files[name] = str(p)
    return params, files


def load_summary(tuned_dir: Path) -> dict | None:
    """The box pass rates of ``tuned_dir/summary.json`` (None if absent).

    Expected shape: ``{"pass_rate": {controller: {label: fraction}}}`` where
    ``label`` names a case (for example ``"0.5 Hz"``, ``"1 Hz"``,
    ``"defaults 0.5 Hz"``) and the fraction is in [0, 1].

    Raises:
      ParameterError: the file exists but does not have that shape.
    """
    p = locate(Path(tuned_dir) / SUMMARY)
    if not p.is_file():
        return None
    try:
        data = json.loads(p.read_text())
        rates = data["pass_rate"]
        table = {str(c): {str(k): float(v) for k, v in by.items()} for c, by in rates.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise jf.ParameterError(f"{str(p)!r}: expected {{'pass_rate': {{controller: {{case: fraction}}}}}}; "
                                f"could not read it ({type(exc).__name__}: {exc})") from None
    bad = [(c, k, v) for c, by in table.items() for k, v in by.items() if not 0.0 <= v <= 1.0]
    if bad:
        c, k, v = bad[0]
        raise jf.ParameterError(f"{str(p)!r}: pass_rate[{c!r}][{k!r}] = {v!r} is outside the allowed range [0, 1]")
    return {"file": str(p), "pass_rate": table}
