"""Per-part config fingerprints: a part's files are reused only if they were made by the same config.

A part's fingerprint is a hash of what changes its numbers (seeds, durations,
worlds, controllers, every controller's parameter values, dtype, the package
version) and, for ``figures``, the figure options; the output folder and the
``--force`` flag are not in it, nor the file a parameter set came from (the
values are). It is stored in ``<part>.json``; :func:`state` compares.

The hash is the package's one config fingerprint, :func:`jaxforce.rundir.fingerprint`.
"""

from __future__ import annotations

import json
from pathlib import Path

import jaxforce as jf
from jaxforce import rundir

# Config keys that change no number of any part.
_NOT_HASHED = ("out", "param_files", "label", "figures")
# Per part, config keys that matter only to it.
_PART_ONLY = {"figures": ("figures",)}


def part_config(config: dict, part: str) -> dict:
    """The config entries part ``part`` depends on (``config``: :meth:`experiments.config.Config.as_dict`)."""
    keep = {k: v for k, v in config.items() if k not in _NOT_HASHED}
    for k in _PART_ONLY.get(part, ()):
        keep[k] = config[k]
    keep["part"] = part
    keep["jaxforce"] = jf.__version__
    return keep


def fingerprint(config: dict, part: str) -> str:
    """:func:`jaxforce.rundir.fingerprint` of :func:`part_config`."""
    return rundir.fingerprint(part_config(config, part))


def stored(path: Path) -> str | None:
    """The fingerprint stored in a part's JSON (None: no file, unreadable, or written before fingerprints)."""
    try:
        return json.loads(Path(path).read_text()).get("fingerprint")
    except (OSError, ValueError, AttributeError):
        return None


def state(path: Path, fp: str) -> str:
    """``"missing"`` (no file), ``"match"`` (same fingerprint) or ``"mismatch"`` (another config made it)."""
    if not Path(path).exists():
        return "missing"
    return "match" if stored(path) == fp else "mismatch"
