"""Status classes of a sweep's runs, read generically from :data:`jaxforce.simulate.STATUS_NAMES`.

Every code the simulator defines is one class (``STATUS_NAMES``: code ->
name). A code is *diverged* when the simulator stopped the run (its metrics
are partial and reported as NaN; ``jaxforce.simulate.DIVERGED_CODES``) and
*diagnosed* otherwise (the run went to the end but is not ok: a limit cycle,
lost contact, saturation; its metrics are kept). Only ``OK`` is ok.
"""

from __future__ import annotations

import numpy as np


def names() -> dict[int, str]:
    """``{code: name}`` of every status the simulator reports."""
    from ..simulate import STATUS_NAMES

    return {int(c): n for c, n in STATUS_NAMES.items()}


def ok_code() -> int:
    from ..simulate import OK

    return int(OK)


def diverged_codes() -> frozenset[int]:
    """Codes of runs the simulator stopped (every code but ok where the simulator lists none)."""
    import importlib

    sim = importlib.import_module("..simulate", __package__)  # the module (jaxforce.simulate is also the function)
    codes = getattr(sim, "DIVERGED_CODES", None)
    if codes is None:
        codes = [c for c in names() if c != ok_code()]
    return frozenset(int(c) for c in codes)


def is_diverged(code) -> np.ndarray:
    """Elementwise: was the run stopped (metrics partial)?"""
    return np.isin(np.asarray(code), sorted(diverged_codes()))


def label(code: int) -> str:
    """The ``status`` column's value: ``ok``, ``diverged``, or the diagnosed class's name."""
    code = int(code)
    if code == ok_code():
        return "ok"
    if code in diverged_codes():
        return "diverged"
    return names().get(code, f"status {code}")


def classes() -> list[str]:
    """Every value the ``status`` column can take, ``ok`` first, ``diverged`` second."""
    out = ["ok", "diverged"]
    for c in sorted(names()):
        if label(c) not in out:
            out.append(label(c))
    return out
