"""One overwrite and resume policy for every command's output folder.

A run folder holds ``run.json``: the command, the fingerprint of the config
that determines its results, that config, the jaxforce version, one
record per finished *part* (a unit of work and the files it wrote, with the
fingerprint of what it depended on), and the ``invocations`` that started and
resumed it (command line, time, version, git commit: a resumed run's results
may come from several). The policy, for ``prepare(out_dir,
config, command=..., force=..., resume=...)``:

=====================================  =================  ==================  =====================
folder                                 default            ``resume=True``     ``force=True``
=====================================  =================  ==================  =====================
missing or empty                       start              error (nothing)     start
``run.json``, same command and config  start afresh [1]_  continue            start afresh
``run.json``, other command or config  error              error               start afresh [2]_
files but no ``run.json``              error              error (nothing)     start afresh [2]_
=====================================  =================  ==================  =====================

.. [1] the parts already recorded are forgotten and recomputed (their files stay, listed as
   ``earlier_files``, until the run rewrites them or a ``--force`` deletes them);
   ``resume="auto"`` (for commands that resume by default, such as
   ``sweep``) continues here instead, and starts where there is nothing.
.. [2] the files of the old run's recorded parts (and its ``earlier_files``) are
   deleted first, so no stale result survives under the new ``run.json``; other
   files, and anything outside the folder, are left.

``force`` together with ``resume=True`` is refused (inconsistent flags).
Every refusal is a :class:`~jaxforce.ParameterError` (CLI exit 2) naming the
folder and what differs, raised before anything is computed.

A command uses it like this::

    rd = rundir.prepare(args.out, config, command="sweep", force=args.force, resume=args.resume)
    for chunk in chunks:
        fp = rundir.fingerprint({"chunk": chunk.index, "points": chunk.points})
        if rd.part_ok(f"chunk-{chunk.index}", fp):
            continue                        # done in an earlier run with the same config
        write(rd.path / f"chunk-{chunk.index}.npz")
        rd = rd.mark_part(f"chunk-{chunk.index}", fp, [f"chunk-{chunk.index}.npz"])

``mark_part`` rewrites ``run.json`` atomically after every part, so an
interrupted run resumes after its last finished part.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any, Iterable, Literal

import numpy as np

from .io import atomic_write_text, command_line, ensure_writable_dir, git_commit
from .validation import ParameterError

RUN_FILE = "run.json"
"""The name of the record in every run folder."""


def canonical(config: Any) -> str:
    """The canonical JSON text of ``config``: sorted keys, arrays as lists, floats by ``repr``."""

    def default(o):
        a = np.asarray(o)
        return a.item() if a.ndim == 0 else a.tolist()

    return json.dumps(config, sort_keys=True, separators=(",", ":"), default=default)


def fingerprint(config: Any) -> str:
    """A 16-hex-digit SHA-256 fingerprint of ``config`` (any JSON-able value; see :func:`canonical`)."""
    return hashlib.sha256(canonical(config).encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class RunDir:
    """A prepared run folder (immutable: :meth:`mark_part` returns the updated one).

    Attributes:
      path: the folder.
      command: the command that owns it (``simulate``, ``sweep``, ...).
      fingerprint: fingerprint of the run's config.
      resumed: True when an earlier run with the same fingerprint is continued.
      parts: name -> ``{"fingerprint": ..., "files": [...], "finished": ...}`` of the finished parts.
    """

    path: Path
    command: str
    fingerprint: str
    resumed: bool
    parts: dict

    def part_ok(self, name: str, fingerprint: str) -> bool:
        """Whether part ``name`` finished with the same ``fingerprint`` and all its files still exist."""
        rec = self.parts.get(name)
        return bool(rec) and rec["fingerprint"] == fingerprint and all((self.path / f).exists() for f in rec["files"])

    def mark_part(self, name: str, fingerprint: str, files: Iterable[str | Path]) -> "RunDir":
        """Record part ``name`` as finished (files relative to :attr:`path`); rewrites ``run.json``.

        The files an earlier record of the same part named, and that still exist, stay in its list (a
        resumed run that draws its figures in another format keeps the first ones recorded, so that a
        later ``--force`` deletes them too)."""
        rel = list(dict.fromkeys(self._relative(f) for f in files))
        rel += [f for f in (self.parts.get(name) or {}).get("files", []) if f not in rel and (self.path / f).exists()]
        parts = {**self.parts, name: {"fingerprint": fingerprint, "files": rel,
                                      "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}}
        new = dataclasses.replace(self, parts=parts)
        record = json.loads((self.path / RUN_FILE).read_text())
        record["parts"] = parts
        atomic_write_text(self.path / RUN_FILE, json.dumps(record, indent=2))
        return new

    def drop_stale(self, name: str, files: Iterable[str | Path]) -> None:
        """Delete the files that an earlier record of part ``name`` named and ``files`` does not: outputs
        derived from the same results (a figure of another metric or format), which would otherwise sit
        beside the new ones. Only for parts whose files are all rewritten from results kept elsewhere."""
        keep = {self._relative(f) for f in files}
        for f in (self.parts.get(name) or {}).get("files", []):
            if f not in keep:
                (self.path / f).unlink(missing_ok=True)

    def _relative(self, f: str | Path) -> str:
        """``f`` relative to :attr:`path`: a name in the folder stays; a path (absolute, or relative to the
        working directory, such as ``runs/simulate/metrics.json``) inside the folder is made relative.

        Raises:
          ValueError: ``f`` is outside the folder (a run records only its own files, which ``--force``
            may delete).
        """
        p = Path(f)
        root = self.path.resolve()
        if p.is_absolute() or (p.exists() and not (self.path / p).exists()):  # a path (absolute, or from the cwd)
            q = p.resolve()
        else:  # a name in the folder
            q = (self.path / p).resolve()
        if not q.is_relative_to(root):
            raise ValueError(f"{str(f)!r} is not inside the run folder {str(self.path)!r}")
        return os.path.relpath(q, root)

    def part(self, name: str) -> dict | None:
        """The record of part ``name``, or ``None``."""
        return self.parts.get(name)


def read_record(out_dir: str | Path) -> dict | None:
    """The ``run.json`` of a folder, or ``None`` when there is none (an unreadable one is an error)."""
    f = Path(out_dir) / RUN_FILE
    if not f.exists():
        return None
    try:
        rec = json.loads(f.read_text())
        if not isinstance(rec, dict) or not {"command", "fingerprint"} <= set(rec):
            raise ValueError("missing keys")
    except (OSError, ValueError) as exc:
        raise ParameterError(f"output folder {str(out_dir)!r}: {RUN_FILE} is unreadable ({exc}); remove it or use "
                             "another --out") from None
    return rec


def differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    """``path: old -> new`` (``path added`` / ``removed``) for every leaf where two JSON-able configs differ:
    what a refusal names."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            p = f"{prefix}.{k}" if prefix else str(k)
            if k not in old:
                out.append(f"{p} added")
            elif k not in new:
                out.append(f"{p} removed")
            else:
                out += differences(old[k], new[k], p)
        return out
    if canonical(old) == canonical(new):
        return []
    a, b = _short_pair(canonical(old), canonical(new))
    return [f"{prefix or 'config'}: {a} -> {b}"]


def check_same_study(path: Path, study_of, study: dict, what: str) -> None:
    """Refuse to replace a result file that no ``run.json`` records (written by an older version, or into a
    folder shared with other results) unless it is of the same study: ``study_of(doc)`` reads the study
    from the file's JSON, compared with ``study`` by :func:`differences`. The caller skips this with
    ``--force``.

    Raises:
      ParameterError: the file is unreadable, or holds another study (naming what differs).
    """
    where = f"output folder {str(Path(path).parent)!r}"
    try:
        old = study_of(json.loads(Path(path).read_text()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError, StopIteration):
        raise ParameterError(f"{where}: {Path(path).name} is not a {what} this version reads; use --force to "
                             "replace it, or another --out") from None
    diffs = differences(old, study)
    if diffs:
        raise ParameterError(f"{where} holds the {what} of another study ({', '.join(diffs[:3])}); use --force "
                             "to replace it, or another --out")


def _short_pair(a: str, b: str, width: int = 40) -> tuple[str, str]:
    """Two differing texts cut to about ``width`` characters each, both from a little before the first
    character where they differ (so two long paths show their differing parts, not their common start)."""
    k = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
    start = max(0, k - 8) if max(len(a), len(b)) > width else 0

    def cut(t: str) -> str:
        head = "..." if start else ""
        rest = t[start:]
        return head + (rest if len(head + rest) <= width else rest[:width - len(head) - 3] + "...")

    return cut(a), cut(b)


def prepare(out_dir: str | Path, config: dict, *, command: str, force: bool = False,
            resume: bool | Literal["auto"] = False) -> RunDir:
    """Apply the policy of the module docstring to ``out_dir`` and return the prepared :class:`RunDir`.

    Args:
      out_dir: the output folder (created if needed).
      config: everything that determines the results (JSON-able; not output
        options such as plot formats). Stored in ``run.json``.
      command: the owning command; a folder of another command is never reused.
      force: overwrite a folder with another config (deleting its recorded parts' files).
      resume: continue a folder with the same config; ``True`` makes "nothing
        to resume" an error, ``"auto"`` starts fresh then.

    Raises:
      ParameterError: inconsistent flags, a folder with another config or
        foreign files without ``force``, nothing to resume with ``resume=True``,
        an unusable folder.
    """
    if force and resume is True:
        raise ParameterError("--force and --resume contradict each other: --resume continues the run in the "
                             "folder, --force replaces it; give one")
    path = Path(out_dir)
    fp = fingerprint(config)
    rec = read_record(path) if path.is_dir() else None
    entries = [e for e in path.iterdir() if not e.name.startswith(".")] if path.is_dir() else []
    where = f"output folder {str(path)!r}"
    if rec is None:
        if resume is True:
            raise ParameterError(f"--resume: nothing to resume in {where} (no {RUN_FILE}); run without --resume "
                                 "to start")
        if entries and not force:
            raise ParameterError(f"{where} holds {len(entries)} file(s) but no {RUN_FILE} (not a jaxforce run, or "
                                 "one from an older version); use --force to write into it, or another --out")
        return _start(path, config, command, fp)
    same = rec["command"] == command and rec["fingerprint"] == fp
    if same and resume and not force:  # forced with resume="auto": start afresh, as the table says
        rec["invocations"] = [*rec.get("invocations", []), _invocation()]
        atomic_write_text(ensure_writable_dir(path) / RUN_FILE, json.dumps(rec, indent=2))
        return RunDir(path, command, fp, True, dict(rec.get("parts") or {}))
    if not same and not force:
        if rec["command"] != command:
            why = f"holds a `jaxforce {rec['command']}` run, not a `{command}` one"
        else:
            diffs = differences(rec.get("config"), config)
            why = (f"holds a run with another config (fingerprint {rec['fingerprint']}, this one {fp}; "
                   + ", ".join(diffs[:3]) + (f" and {len(diffs) - 3} more" if len(diffs) > 3 else "") + ")")
        raise ParameterError(f"{where} {why}; use --force to overwrite it, or another --out")
    old_files = recorded_files(path, rec)
    if not same:  # forced: no stale result of the old run may survive under the new record
        for f in old_files:
            (path / f).unlink(missing_ok=True)
        old_files = []
    # the same config started afresh: its earlier files stay, and stay recorded, so that a later --force
    # deletes them too (a figure format or a plot the new run no longer writes would survive it otherwise)
    return _start(path, config, command, fp, earlier=[f for f in old_files if (path / f).exists()])


def recorded_files(path: Path, rec: dict) -> list[str]:
    """Every file ``rec`` (a ``run.json``) records, its parts' and its ``earlier_files``, that lies inside
    ``path`` (relative to it); a record of an older version may name an absolute path, which is kept
    only if it is inside the folder."""
    names = [f for part in (rec.get("parts") or {}).values() for f in part.get("files", [])]
    names += list(rec.get("earlier_files") or [])
    root, out = path.resolve(), []
    for f in names:
        q = (path / f).resolve()
        if q.is_relative_to(root) and q != root:
            rel = os.path.relpath(q, root)
            if rel not in out:
                out.append(rel)
    return out


def _invocation() -> dict:
    """Who touched the run: the command line, the time, and the jaxforce version and git commit."""
    from ._version import __version__

    return {"argv": command_line(), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "jaxforce_version": __version__,
            "git": git_commit()}


def _start(path: Path, config: dict, command: str, fp: str, earlier: list[str] = ()) -> RunDir:
    from ._version import __version__

    path = ensure_writable_dir(path)
    record = {"command": command, "fingerprint": fp, "jaxforce_version": __version__,
              "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "config": json.loads(canonical(config)), "parts": {},
              "earlier_files": list(earlier), "invocations": [_invocation()]}
    atomic_write_text(path / RUN_FILE, json.dumps(record, indent=2))
    return RunDir(path, command, fp, False, {})
