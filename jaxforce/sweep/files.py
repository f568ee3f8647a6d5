"""A sweep's files: the point table as CSV / NPZ, the summary, the plots and the manifest."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from .._pytree import to_dict
from ..io import atomic_savez, atomic_write_text, manifest, write_json
from ..validation import ParameterError
from .table import INT_COLUMNS, STR_COLUMNS

#: Above this many rows only ``points.npz`` is written (a CSV would be slow and huge).
CSV_MAX_ROWS = 1_000_000


def write_csv(path: str | os.PathLike, table: dict[str, np.ndarray]) -> None:
    """Write the point table as CSV (floats with 17 significant digits, so it round-trips)."""
    import csv
    import io as _io

    keys = list(table)
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys)
    cols = [table[k] for k in keys]
    fmt = [(lambda v: repr(float(v))) if np.asarray(c).dtype.kind == "f" else str for c in cols]
    for i in range(len(cols[0]) if cols else 0):
        w.writerow([f(c[i]) for f, c in zip(fmt, cols)])
    atomic_write_text(path, buf.getvalue())


def read_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a point table written by :func:`write_csv` (types restored per column)."""
    import csv

    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ParameterError(f"{str(path)!r} is empty")
    keys, data = rows[0], rows[1:]
    out = {}
    for j, k in enumerate(keys):
        col = [r[j] for r in data]
        if k in STR_COLUMNS:
            out[k] = np.array(col, dtype=str)
        elif k in INT_COLUMNS:
            out[k] = np.array([int(v) for v in col], dtype=np.int64)
        else:
            out[k] = np.array([float(v) for v in col], dtype=float)
    return out


def save_npz(path: str | os.PathLike, table: dict[str, np.ndarray]) -> None:
    """Write the point table as NPZ (atomic)."""
    atomic_savez(Path(path), **{k: np.asarray(v) for k, v in table.items()})


def load_table(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read ``points.npz`` or ``points.csv``, or a sweep's output folder (its ``points.npz``).

    Raises:
      ParameterError: no such file, or a folder without ``points.npz``.
    """
    from ..validation import ParameterError

    p = Path(path)
    if p.is_dir():
        p = p / "points.npz"
    if not p.is_file():
        raise ParameterError(f"sweep table {str(path)!r}: no such file; allowed: a points.npz or points.csv, or "
                             "the output folder of a sweep")
    if p.suffix == ".npz":
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    return read_csv(p)


def write_outputs_to(r, out: Path) -> list[Path]:
    """Write ``points.csv`` (up to :data:`CSV_MAX_ROWS` rows), ``points.npz``, ``summary.json``,
    ``summary.txt``, the plots (:func:`jaxforce.sweep.plots.plot_sweep`) and ``manifest.json``."""
    import jax

    from .plots import plot_sweep
    from .summary import format_summary

    p = r.plan
    written = []
    n_rows = len(r.table["point"])
    if n_rows <= CSV_MAX_ROWS:
        write_csv(out / "points.csv", r.table)
        written.append(out / "points.csv")
    else:
        from .plan import SweepWarning

        warnings.warn(f"{n_rows} rows: points.csv skipped (over {CSV_MAX_ROWS}); use points.npz", SweepWarning,
                      stacklevel=2)
    save_npz(out / "points.npz", r.table)
    write_json(out / "summary.json", r.summary)
    atomic_write_text(out / "summary.txt", format_summary(r.summary) + "\n")
    written += [out / "points.npz", out / "summary.json", out / "summary.txt"]
    written += plot_sweep(r.table, p, out)
    man = manifest(
        p.config.as_dict(),
        seed=p.config.seed,
        n_points=p.design.n,
        axes=list(p.design.names),
        controllers={n: to_dict(prm) for n, _, prm in p.controllers},
        world=to_dict(p.world),  # resolved: a --membrane file's values, not only its path
        chunk_size=p.chunk_size,
        n_devices=p.n_devices,
        process_count=jax.process_count(),
        bytes_per_point_estimate=p.bytes_per_point,
        compiled_memory=r.memory,
        notes=list(p.notes),
        n_computed_chunks=r.n_computed,
        n_reused_chunks=r.n_reused,
        compile_s=r.compile_s,
        run_s=r.run_s,
        throughput_sims_per_s=r.throughput,
        files=[f.name for f in written],
    )
    write_json(out / "manifest.json", man)
    written.append(out / "manifest.json")
    return written


def _finite_or_none(obj):
    """``obj`` with every NaN / infinity replaced by ``None`` (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def result_json(r) -> dict:
    """A machine-readable summary of a :class:`jaxforce.sweep.SweepResult` (``jaxforce sweep --json``):
    strict JSON (NaN written as ``null``)."""
    p = r.plan
    return _finite_or_none({
        "n_points": p.design.n,
        "axes": list(p.design.names),
        "controllers": [n for n, _, _ in p.controllers],
        "n_steps": p.n_steps,
        "chunk_size": p.chunk_size,
        "n_devices": p.n_devices,
        "summary": r.summary,
        "notes": list(p.notes),
        "n_computed_chunks": r.n_computed,
        "n_reused_chunks": r.n_reused,
        "compile_s": r.compile_s,
        "run_s": r.run_s,
        "throughput_sims_per_s": r.throughput,
        "out_dir": str(r.out_dir) if r.out_dir is not None else None,
        "files": [str(f) for f in r.files],
    })
