"""Status classes of a sweep's runs, read generically from :data:`jaxforce.simulate.STATUS_NAMES`.

Every code the simulator defines is one class (``STATUS_NAMES``: code ->
name). A code is *diverged* when the simulator stopped the run (its metrics
are partial and reported as NaN; ``jaxforce.simulate.DIVERGED_CODES``) and
*diagnosed* otherwise (the run went to the end but is not ok: a limit cycle,
lost contact, saturation; its metrics are kept). Only ``OK`` is ok.
"""

from __future__ import annotations

import numpy as np

from ..simulate import DIVERGED_CODES, OK, STATUS_NAMES, is_diverged  # noqa: F401  (is_diverged re-exported)


def names() -> dict[int, str]:
    """``{code: name}`` of every status the simulator reports."""
    return {int(c): n for c, n in STATUS_NAMES.items()}


def ok_code() -> int:
    return int(OK)


def diverged_codes() -> frozenset[int]:
    """Codes of runs the simulator stopped (metrics partial)."""
    return frozenset(int(c) for c in DIVERGED_CODES)


def counts(code) -> dict[str, int]:
    """Runs per status name (every name, zeros included; ``unknown`` for codes the simulator does not define)."""
    code = np.asarray(code)
    out = {nm: int(np.sum(code == c)) for c, nm in sorted(names().items())}
    unknown = int(np.sum(~np.isin(code, list(names()))))
    if unknown:
        out["unknown"] = unknown
    return out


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
