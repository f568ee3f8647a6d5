"""Where the repository's shipped tuning files are found: configs, tuned gain sets, benchmark records.

Shipped files are named by their path from the repository root (``tuning/configs/tissue_box_proposed.toml``,
``tuning/results/tissue_box/proposed/best_params.json``), as the docs, configs and records quote them.
:func:`locate` keeps such a path when it exists from the working directory (run from the repository root,
or a file of the user's own of that name) and otherwise takes the file of the checkout this package was
imported from, so ``jaxforce map``, ``jaxforce box``, ``jaxforce experiment all --tuned`` and
``jaxforce tune --config tuning/configs/...`` work from any folder. Outputs are written where the caller
says, relative to the working directory.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
"""The root of the checkout that holds this ``tuning`` package (its ``tuning/configs``, ``tuning/results``)."""


def locate(path: str | os.PathLike) -> Path:
    """``path`` itself when it is absolute or exists from the working directory, else ``REPO / path`` when
    that exists, else ``path`` unchanged (the caller's error then names it as given)."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    q = REPO / p
    return q if q.exists() else p
