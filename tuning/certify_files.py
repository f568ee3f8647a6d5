"""Certify parameter files on a tune config's worlds, without tuning (``jaxforce tune --certify FILE``).

    jaxforce tune --config tuning/configs/tissue_box_proposed.toml \
        --certify tuning/results/tissue_box/proposed/best_params.json --out runs/certify

The same certificate as a tuning run's (:func:`tuning.certify.certify`): the nominal stability report
(Property 1, Lyapunov solution, sampled-loop radius) and the sampled-loop radius of every training and
held-out world of the config, plus each set's exact-sign objective; a file is certified when every
verdict passes and every radius is <= ``optimizer.radius_max``. For gains from elsewhere (a hand-tuned
set, a set of an older version, another tuner's), and to re-check a shipped set after the certificate
changed. Writes ``certify.json`` (every record, the manifest) and ``certify.md`` into a run folder
(:mod:`jaxforce.rundir`: another config or other files are refused unless ``--force``).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Sequence

from jaxforce import ParameterError
from jaxforce.validation import repeated

RESULT_FILES = ("certify.json", "certify.md")


def load_files(cfg, files: Sequence[str]) -> list[tuple[str, object]]:
    """``[(path, params)]`` of parameter files of the config's controller (ParameterError, naming the file,
    for an unreadable file or one of another controller); before anything compiles."""
    from jaxforce.io import load_params

    if repeated(map(str, files)):
        raise ParameterError(f"--certify {' '.join(map(str, files))}: a file given twice; allowed: distinct files")
    return [(str(f), load_params(f, expect=cfg.controller)[1]) for f in files]


def study(cfg, files: Sequence[str]) -> dict:
    """The run folder's config: the tune config's worlds and objective, and each file's content (sha256)."""
    from .optimize import run_record

    return {"tune_config": run_record(cfg.as_dict()),
            "files": {str(f): hashlib.sha256(Path(f).read_bytes()).hexdigest() for f in files}}


def certify_files(cfg, files: Sequence[str], out_dir: str | Path, *, force: bool = False) -> dict:
    """Certify each parameter file on the config's training and held-out worlds; write the run folder.

    Returns:
      ``{"config", "radius_max", "files": {path: record}}``; each record is :func:`tuning.certify.certify`'s
      (``stability``, ``sets``) with ``passes`` (per set and ``both``) and ``certified`` (``None`` in float32,
      which certifies nothing).
    """
    from jaxforce import rundir
    from jaxforce.io import atomic_write_text, manifest, write_json

    from . import certify as cert
    from .pipeline import certify_point, setup

    loaded = load_files(cfg, files)
    conf = study(cfg, files)
    rd = rundir.prepare(out_dir, conf, command="tune --certify", force=force)
    s = setup(cfg)
    out = {"config": cfg.name, "radius_max": cfg.optimizer.radius_max, "n_train": s.train.size,
           "n_heldout": s.heldout.size, "files": {path: certify_point(s, cert.exact(params)) for path, params in loaded}}
    doc = dict(out, manifest=manifest(conf, cfg.seed))
    write_json(rd.path / "certify.json", doc)
    atomic_write_text(rd.path / "certify.md", markdown(out))
    rd.mark_part("results", rd.fingerprint, [rd.path / f for f in RESULT_FILES])
    return out


def nominal(rec: dict) -> str:
    """The nominal report's verdicts that the certificate reads (:data:`tuning.certify.CERTIFICATE_VERDICTS`,
    those that apply), e.g. ``property1 ok, lyapunov ok, sampled_loop FAIL``."""
    from .certify import CERTIFICATE_VERDICTS

    v = rec["stability"].get("verdicts", {})
    return ", ".join(f"{k} {'ok' if v[k] else 'FAIL'}" for k in CERTIFICATE_VERDICTS if v.get(k) is not None)


def lines(out: dict) -> list[str]:
    """One line per file and set: objective, worst radius, verdict."""
    rows = []
    for path, rec in out["files"].items():
        for name, sset in rec["sets"].items():
            worst = sset["radius"]["max"]
            rows.append(f"{path} [{name}, {len(sset['radius']['radius'])} worlds]: objective {sset['loss']:.4g}, "
                        f"worst sampled-loop radius {worst:.4f} (<= {out['radius_max']:g}: "
                        f"{'yes' if math.isfinite(worst) and worst <= out['radius_max'] else 'NO'}), "
                        f"passes {rec['passes'][name]}")
        verdict = {True: "CERTIFIED", False: "NOT certified", None: "float32: nothing is certified"}
        rows.append(f"{path}: {verdict[rec['certified']]} (nominal world: {nominal(rec)})")
    return rows


def markdown(out: dict) -> str:
    head = [f"# Certificate of parameter files: {out['config']}", "",
            f"Sampled-loop radius margin `radius_max = {out['radius_max']:g}`; {out['n_train']} training and "
            f"{out['n_heldout']} held-out scenarios (radius: worst over each set's distinct worlds and forces, "
            "dimensionless; objective: the config's, exact sign).", "",
            "| file | train objective | train worst radius | held-out objective | held-out worst radius | "
            "nominal world | certified |", "|---|---|---|---|---|---|---|"]
    for path, rec in out["files"].items():
        tr, ho = rec["sets"]["train"], rec["sets"]["heldout"]
        head.append(f"| `{path}` | {tr['loss']:.4g} | {tr['radius']['max']:.4f} | {ho['loss']:.4g} | "
                    f"{ho['radius']['max']:.4f} | {nominal(rec)} | "
                    f"{rec['certified']} |")
    return "\n".join(head) + "\n"
