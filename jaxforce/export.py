"""Tuned gains for a hardware controller: a parameter file as JSON, YAML or a C header.

All three carry the schema version, the jaxforce version, the controller,
the sample time ``Ts`` and the source file, and every parameter with its
unit and the paper's equation (from :mod:`jaxforce.units`). Values are the
complete parameter set (defaults filled in), printed with ``repr`` so that
they read back bit-exact.

C header names are ``JF_`` plus the dotted path upper-cased with ``.`` as
``_`` (``gains.mu`` -> ``JF_GAINS_MU``); when two paths differ only in case
(MFITSMC's ``k1`` and ``K1``) both keep their case (``JF_k1``, ``JF_K1``).
Arrays are ``static const double`` arrays with ``_DIM0``, ``_DIM1`` size
macros::

    #define JF_GAINS_MU 10.0 /* -, eq. 13 */
    #define JF_RBF_CENTRES_DIM0 27
    static const double JF_RBF_CENTRES[27][3] = {{0.0, -1.0, -1.0}, ...}; /* -, eq. 17 */

Gains for hardware must pass the certificate the tuner applies to its points on the nominal world
(:func:`certificate_problems`: the verdicts :data:`CERTIFICATE_VERDICTS` of
:func:`jaxforce.stability_report`, exact sign, in the world the file was tuned for) and must not be
marked ``certified: false`` by ``jaxforce tune``. ``jaxforce export`` refuses other gains unless
``--allow-unstable``; then every format carries the warning (``warnings`` of :func:`export`): a
comment line in the C header and the YAML, ``certified: false`` and a ``note`` in the JSON.
"""

from __future__ import annotations

import json
import re
import numpy as np

from .io import ParamsFile, params_to_json
from .units import leaves, quantity
from .validation import ParameterError

FORMATS = ("json", "yaml", "c-header")
"""Export formats."""

from .analysis.stability import CERTIFICATE_VERDICTS  # noqa: E402  (re-exported: the verdicts export checks)


def certificate_world(pf: ParamsFile):
    """The nominal world of ``pf``'s certificate: the default world with the file's ``Ts`` and, where the
    file names a membrane preset (``membrane``, as ``jaxforce tune --per-scenario`` writes), that membrane."""
    from .world.contact import MEMBRANES
    from .world.presets import World

    kw = {}
    if pf.Ts is not None:
        kw["Ts"] = float(pf.Ts)
    m = pf.extra.get("membrane")
    if isinstance(m, str) and m in MEMBRANES:
        kw["membrane"] = MEMBRANES[m]
    return World(**kw)


def _verdict_problem(key: str, rep: dict) -> str:
    yes = lambda b: "yes" if b else "NO"
    if key == "property1":
        return (f"Property 1 (Hurwitz) fails: s^2 + {rep['k_mu']:.4g} s + {rep['k_beta']:.4g}; "
                "allowed: both coefficients > 0")
    if key == "lyapunov":
        return (f"Lyapunov solution P fails: residual {rep['lyap_residual']:.2g} (tol {rep['lyap_tol']:.0e}), "
                f"symmetric {yes(rep['P_symmetric'])}, P > 0 {yes(rep['P_posdef'])}")
    if key == "sampled_loop":
        settled = rep.get("loop_settled", {})
        bad = [f"{r:.3g} at {F0} N" + ("" if settled.get(F0, True) else " (force not reached: penalty)")
               for F0, r in rep["loop_radius"].items() if not r < 1.0]
        return f"sampled-loop radius {', '.join(bad)}; allowed: < 1"
    return f"{key} fails"


def certificate_problems(pf: ParamsFile, ctrl=None) -> list[str]:
    """Why ``pf``'s gains are not fit for hardware; empty when they pass.

    One phrase per verdict of :data:`CERTIFICATE_VERDICTS` that fails in the stability report of the
    exact-sign gains on :func:`certificate_world` (radii dimensionless, forces in N), and one when the
    file records ``certified: false`` (``jaxforce tune`` found it uncertified on its tuning worlds).
    Run with ``jax_enable_x64`` (the CLI does): the tuner certifies in float64 only.
    """
    from .analysis.stability import exact_sign, stability_report
    from .controllers import controller

    flag = pf.extra.get("certified")
    if flag is not None and not isinstance(flag, bool):  # "false" or 0 must not pass as certified
        raise ParameterError(f"parameter file {str(pf.path)!r}: certified = {flag!r}; allowed: true, false or "
                             "null (as jaxforce tune writes it)")
    ctrl = controller(pf.controller) if ctrl is None else ctrl
    world = certificate_world(pf)
    rep = stability_report(ctrl, exact_sign(pf.params), world).as_dict()
    where = f" (nominal world, Ts = {world.Ts:g} s)"
    out = [_verdict_problem(k, rep) + where for k in CERTIFICATE_VERDICTS if rep["verdicts"].get(k) is False]
    if pf.extra.get("certified") is False:
        worst = pf.extra.get("worst_radius")
        detail = ""
        if isinstance(worst, dict) and worst:
            detail = "; its worst sampled-loop radius: " + ", ".join(
                f"{k} {v:.4g}" if isinstance(v, (int, float)) else f"{k} {v}" for k, v in worst.items())
        out.append(f"the file says it is not certified on its tuning worlds (certified: false{detail})")
    return out


def warning_text(problems) -> str:
    """The one-line warning the exported files carry (empty without problems)."""
    if not problems:
        return ""
    return ("WARNING: NOT CERTIFIED for hardware (exported with --allow-unstable): " + "; ".join(problems))


def _num(x) -> str:
    v = float(x)
    return repr(v)


def _comment(params, path: str) -> str:
    q = quantity(params, path)
    if q is None:
        return ""
    return ", ".join(p for p in (q.unit, q.eq) if p)


def _header_doc(pf: ParamsFile) -> dict:
    from ._version import __version__
    from .world.presets import World

    Ts = pf.Ts if pf.Ts is not None else World().Ts
    doc = params_to_json(pf.controller, pf.params, Ts)
    doc["jaxforce_version"] = __version__
    doc["source"] = str(pf.path)
    doc["source_jaxforce_version"] = pf.jaxforce_version
    doc["source_schema_version"] = pf.schema_version
    return doc


def to_json(pf: ParamsFile, warnings=()) -> str:
    """A schema-2 parameter file (complete, with units and ``Ts``), readable by :func:`jaxforce.io.load_params`.

    With ``warnings`` (:func:`certificate_problems`): ``certified: false`` and the warning in ``note``
    (the source's note after it)."""
    doc = _header_doc(pf)
    doc.update({k: v for k, v in pf.extra.items() if k not in doc})
    if warnings:
        old = doc.get("note")
        doc["certified"] = False
        doc["note"] = warning_text(warnings) + (f" (source note: {old})" if old else "")
    return json.dumps(doc, indent=2) + "\n"


def _yaml_scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a YAML double-quoted scalar
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_yaml_scalar(x) for x in v) + "]"
    return _num(v)


def to_yaml(pf: ParamsFile, warnings=()) -> str:
    """YAML (block mappings, flow lists, units as comments), written without a YAML library; ``warnings``
    (:func:`certificate_problems`) as a comment line below the first."""
    doc = _header_doc(pf)
    lines = [f"# jaxforce {doc['jaxforce_version']} export of {doc['source']}: units and equations in comments"]
    if warnings:
        lines.append("# " + " ".join(warning_text(warnings).split()))

    def block(d: dict, indent: int, prefix: str):
        for k, v in d.items():
            pad = "  " * indent
            path = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                lines.append(f"{pad}{k}:")
                block(v, indent + 1, path)
                continue
            if isinstance(v, list) and v and isinstance(v[0], list):
                lines.append(f"{pad}{k}:" + (f"  # {c}" if (c := _comment(pf.params, path)) else ""))
                lines.extend(f"{pad}  - {_yaml_scalar(row)}" for row in v)
                continue
            c = _comment(pf.params, path) if indent else ("s, controller sample time" if k == "Ts" else "")
            lines.append(f"{pad}{k}: {_yaml_scalar(v)}" + (f"  # {c}" if c else ""))

    top = {k: v for k, v in doc.items() if k not in ("units", "params")}
    block(top, 0, "")
    lines.append("params:")
    block(doc["params"], 1, "")
    return "\n".join(lines) + "\n"


def c_names(paths: list[str]) -> dict[str, str]:
    """Dotted path -> C identifier (see the module docstring)."""
    upper = {p: "JF_" + re.sub(r"\W", "_", p.replace(".", "_")).upper() for p in paths}
    counts: dict[str, int] = {}
    for n in upper.values():
        counts[n] = counts.get(n, 0) + 1
    return {p: (n if counts[n] == 1 else "JF_" + re.sub(r"\W", "_", p.replace(".", "_"))) for p, n in upper.items()}


def _c_array(a: np.ndarray) -> str:
    if a.ndim == 1:
        return "{" + ", ".join(_num(x) for x in a) + "}"
    return "{" + ", ".join(_c_array(r) for r in a) + "}"


def to_c_header(pf: ParamsFile, warnings=()) -> str:
    """A C99 header with include guards: one ``#define`` per scalar, one array per array parameter;
    ``warnings`` (:func:`certificate_problems`) as a comment line below the header comment."""
    doc = _header_doc(pf)
    guard = "JAXFORCE_PARAMS_" + re.sub(r"\W", "_", pf.controller).upper() + "_H"
    src = str(pf.path).replace("*/", "* /")
    out = [
        f"/* Controller parameters for hardware: generated by jaxforce {doc['jaxforce_version']} (jaxforce export).",
        f" * Source: {src} (parameter-file schema {pf.schema_version}, written by jaxforce "
        f"{pf.jaxforce_version or 'unknown'}).",
        f" * Controller: {pf.controller}. Comments: unit, equation of the paper. Do not edit; regenerate.",
        " */",
        *([f"/* {' '.join(warning_text(warnings).split()).replace('*/', '* /')} */"] if warnings else []),
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define JF_SCHEMA_VERSION {doc['schema_version']}",
        f'#define JF_JAXFORCE_VERSION "{doc["jaxforce_version"]}"',
        f'#define JF_CONTROLLER "{pf.controller}"',
        f"#define JF_SOURCE {json.dumps(str(pf.path))}",
        f"#define JF_TS {_num(doc['Ts'])} /* s, controller sample time */",
        "",
    ]
    vals = leaves(pf.params)
    names = c_names(list(vals))
    for path, v in vals.items():
        name, c = names[path], _comment(pf.params, path)
        tail = f" /* {c} */" if c else ""
        a = np.asarray(v, dtype=float)
        if a.ndim == 0:
            out.append(f"#define {name} {_num(a)}{tail}")
        else:
            out += [f"#define {name}_DIM{i} {n}" for i, n in enumerate(a.shape)]
            dims = "".join(f"[{n}]" for n in a.shape)
            out.append(f"static const double {name}{dims} = {_c_array(a)};{tail}")
    out += ["", f"#endif /* {guard} */", ""]
    return "\n".join(out)


def export(pf: ParamsFile, fmt: str, warnings=()) -> str:
    """The text of ``pf`` in format ``fmt`` (one of :data:`FORMATS`), carrying ``warnings`` (the phrases of
    :func:`certificate_problems`; none: no warning)."""
    from .validation import check_choice

    check_choice("export", "format", fmt, FORMATS)
    return {"json": to_json, "yaml": to_yaml, "c-header": to_c_header}[fmt](pf, tuple(warnings))


def suffix(fmt: str) -> str:
    """The usual file suffix of a format."""
    return {"json": ".json", "yaml": ".yaml", "c-header": ".h"}[fmt]


__all__ = ["CERTIFICATE_VERDICTS", "FORMATS", "c_names", "certificate_problems", "certificate_world", "export",
           "suffix", "to_c_header", "to_json", "to_yaml", "warning_text"]
