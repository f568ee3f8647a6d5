"""Files: controller parameter files, run manifests, trajectories.

A parameter file is JSON (schema version 2, written by :func:`save_params`)::

    {"schema_version": 2, "jaxforce_version": "0.1.0", "controller": "proposed",
     "Ts": 0.001, "units": {"gains.mu": "-", "gains.alpha": "s", ...},
     "params": {... nested fields ...}}

``Ts`` is the sample time (s) the gains are meant for and ``units`` the unit
of every parameter (from :mod:`jaxforce.units`). Only ``controller`` and
``params`` are required: files of schema 1 (without the other keys) and TOML
files with the same layout are read too. ``params`` may be partial: missing
fields keep the controller's defaults. Every value is checked (kind, rank,
finiteness, range, shape); a bad value is a :class:`ParameterError` naming
the field. ``simulate``, ``sweep``, ``experiment``, ``tune`` and ``export``
accept it with ``--params``; ``tune`` writes it.

Every file written here is atomic (a crash leaves the old file or the new
one) and gets the permissions of an ordinary file under the process umask
(``0o666 & ~umask``), so results can be shared.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, Any, Callable, NamedTuple

import numpy as np

from ._pytree import from_dict, to_dict
from .units import check_shapes, same_unit, units_of, unit as unit_of
from .validation import ParameterError, check_range


def read_mapping(path: str | os.PathLike, what: str = "file") -> dict:
    """Read a JSON, TOML or YAML file (by suffix: ``.toml``, ``.yaml``/``.yml``; JSON otherwise) into a dict.

    YAML (what ``jaxforce export --format yaml`` writes) needs PyYAML; without it the error says so.

    Raises:
      ParameterError: naming ``what`` and the path when the file cannot be read or parsed.
    """
    p = Path(path)
    if p.is_dir():
        raise ParameterError(f"{what} {str(p)!r} is a folder; allowed: a JSON, TOML or YAML file")
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"{what} {str(p)!r} cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{what} {str(p)!r} is not UTF-8 text (byte {exc.start}); allowed: a JSON, TOML or "
                             "YAML file") from None
    try:
        if p.suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        elif p.suffix in (".yaml", ".yml"):
            try:
                import yaml
            except ImportError:
                raise ParameterError(f"{what} {str(p)!r} is YAML, and reading YAML needs PyYAML (pip install pyyaml); "
                                     "or give the JSON it was exported from") from None
            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except ParameterError:
        raise
    except Exception as exc:  # json.JSONDecodeError, tomllib.TOMLDecodeError, yaml.YAMLError
        kind = {".toml": "TOML", ".yaml": "YAML", ".yml": "YAML"}.get(p.suffix, "JSON")
        raise ParameterError(f"{what} {str(p)!r} is not valid {kind}: {exc}") from None
    if not isinstance(data, dict):
        raise ParameterError(f"{what} {str(p)!r} must hold a table/mapping at the top level")
    return data


def split_params_spec(spec: str | os.PathLike) -> tuple[str | None, str]:
    """A ``--params`` argument: ``"NAME=FILE"`` -> ``(NAME, FILE)``, ``"FILE"`` -> ``(None, FILE)``.

    A path starting with ``./`` or ``/`` is never split (for file names that contain ``=``).
    """
    spec = str(spec)
    if "=" in spec and not spec.startswith(("./", "/")):
        name, path = spec.split("=", 1)
        if not name.strip() or not path.strip():
            raise ParameterError(f"--params {spec!r}: an empty controller name or file; allowed: NAME=FILE or FILE")
        return name, path
    return None, spec


def load_params_spec(spec: str | os.PathLike) -> tuple[str, Any, str]:
    """:func:`load_params` for a ``[NAME=]FILE`` argument; returns ``(controller name, params, path)``."""
    name, path = split_params_spec(spec)
    got, params = load_params(path, expect=name)
    return got, params, path


SCHEMA_VERSION = 2
"""Version of the parameter-file layout written by :func:`save_params` (files without one are version 1)."""


class ParamsFile(NamedTuple):
    """A parameter file as read by :func:`read_params_file`.

    Attributes:
      controller: registry name of the controller.
      params: its parameter pytree (checked).
      Ts: sample time the gains are for, s (``None`` in schema-1 files).
      schema_version: 1 for files without one.
      jaxforce_version: the version that wrote the file (``None`` if unknown).
      path: the file.
      extra: the other top-level keys (``tuned_by``, ...).
    """

    controller: str
    params: Any
    Ts: float | None
    schema_version: int
    jaxforce_version: str | None
    path: Path
    extra: dict


_HEADER_KEYS = ("schema_version", "jaxforce_version", "controller", "Ts", "units", "params")
METADATA_KEYS = ("tuned_by", "config", "picked", "membrane", "note", "source", "source_jaxforce_version",
                 "source_schema_version", "certified", "worst_radius")
"""Top-level keys of a parameter file that only describe where it came from; any other key is refused
(a misspelt ``units`` would otherwise skip the unit check)."""


def read_params_file(path: str | os.PathLike, expect: str | None = None) -> ParamsFile:
    """Read and check a parameter file (either schema; see the module docstring).

    Args:
      path: JSON or TOML file.
      expect: if given, the controller the caller needs; a file for another
        controller is refused.

    Raises:
      ParameterError: unreadable file, unknown or wrong controller, a newer
        schema, a bad ``Ts``, units that disagree with :mod:`jaxforce.units`,
        unknown fields, a value of the wrong kind, shape or range.
    """
    from ._pytree import leaf_value
    from .controllers import controller

    p = Path(path)
    where = f"parameter file {str(p)!r}"
    data = read_mapping(p, "parameter file")
    if "controller" not in data or "params" not in data:
        raise ParameterError(f"{where} must have the keys 'controller' and 'params'")
    version = data.get("schema_version", 1)
    if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= SCHEMA_VERSION:
        raise ParameterError(f"{where}: schema_version = {version!r} is not supported; allowed: 1 to "
                             f"{SCHEMA_VERSION} (a newer jaxforce wrote it?)")
    name = data["controller"]
    if not isinstance(name, str):
        raise ParameterError(f"{where}: controller = {name!r} must be a controller name (a string)")
    unknown = sorted(set(data) - set(_HEADER_KEYS) - set(METADATA_KEYS), key=str)
    if unknown:
        raise ParameterError(f"{where}: unknown top-level key(s) {unknown}; allowed: "
                             f"{list(_HEADER_KEYS + METADATA_KEYS)}")
    ctrl = controller(name)
    if expect is not None and controller(expect) is not ctrl:
        raise ParameterError(f"{where} is for controller {name!r}, not {expect!r}")
    Ts = data.get("Ts")
    if Ts is not None:
        Ts = leaf_value(Ts, 0.0, f"{p.name}:Ts")
        check_range(f"{p.name}", "Ts", Ts, 0.0, 1.0, lo_open=True)
    params = from_dict(type(ctrl.default_params()), data["params"], where=f"{p.name}:params")
    check_shapes(params, where=f"{p.name}:params")
    units = data.get("units") or {}
    if not isinstance(units, dict):
        raise ParameterError(f"{where}: units = {units!r} must be a table of dotted path = unit")
    for key, u in units.items():
        want = unit_of(params, key)
        if not same_unit(params, key, u):
            raise ParameterError(f"{where}: units.{key} = {u!r} differs from jaxforce's unit {want!r} for that "
                                 "parameter; convert the value to it")
    extra = {k: v for k, v in data.items() if k not in _HEADER_KEYS}
    return ParamsFile(ctrl.name, params, Ts, version, data.get("jaxforce_version"), p, extra)


def load_params(path: str | os.PathLike, expect: str | None = None) -> tuple[str, Any]:
    """Read a parameter file; returns ``(controller name, params)`` (see :func:`read_params_file`)."""
    f = read_params_file(path, expect)
    return f.controller, f.params


def params_to_json(name: str, params: Any, Ts: float | None = None, **extra: Any) -> dict:
    """The schema-2 document of a parameter file.

    Args:
      name: controller name.
      params: its parameter pytree.
      Ts: the sample time the gains are for, s (default: the default world's, 1 ms).
      **extra: further top-level keys, from :data:`METADATA_KEYS` (``tuned_by``, ...).
    """
    from ._version import __version__
    from .world.presets import World

    import dataclasses

    if not dataclasses.is_dataclass(params):  # a dict tree: to_dict and the loader walk dataclass fields
        raise ParameterError(f"params_to_json: params are a {type(params).__name__}; allowed: the controller's "
                             "parameter dataclass (a frozen dataclass registered as a pytree, as default_params() "
                             "returns): parameter files, sweeps and export read fields by name")
    if set(extra) - set(METADATA_KEYS):  # a file jaxforce could not read back
        raise ParameterError(f"params_to_json: key(s) {sorted(set(extra) - set(METADATA_KEYS))} are not "
                             f"parameter-file metadata; allowed: {list(METADATA_KEYS)}")

    return {
        "schema_version": SCHEMA_VERSION,
        "jaxforce_version": __version__,
        "controller": name,
        "Ts": float(World().Ts if Ts is None else Ts),
        "units": units_of(params),
        "params": to_dict(params),
        **extra,
    }


def _umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)
    os.umask(old)
    return old


def atomic_write(path: str | os.PathLike, write: Callable[[IO], None], binary: bool = False) -> None:
    """Write a file atomically: ``write(f)`` fills a temp file in the same folder, which is
    fsynced and renamed over ``path``. A crash leaves either the old file or the new one.
    The file gets ``0o666 & ~umask``, as ``open`` would give it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp creates 0600; the result is an ordinary, shareable file
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    atomic_write(path, lambda f: f.write(text))


def atomic_savez(path: str | os.PathLike, compressed: bool = False, **arrays: Any) -> None:
    """``numpy.savez`` (``savez_compressed`` with ``compressed``) to ``path`` atomically."""
    save = np.savez_compressed if compressed else np.savez
    atomic_write(path, lambda f: save(f, **arrays), binary=True)


def save_params(path: str | os.PathLike, name: str, params: Any, Ts: float | None = None, **extra: Any) -> None:
    """Write a schema-2 parameter file that :func:`load_params` reads (see :func:`params_to_json`)."""
    atomic_write_text(path, json.dumps(params_to_json(name, params, Ts, **extra), indent=2))


def _version_of(dist: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def versions() -> dict[str, str]:
    """Versions of Python, jaxforce and the numerical stack, and the JAX devices."""
    import jax
    import jaxlib
    import optax

    from ._version import __version__

    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "jaxforce": __version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
        "cma": _version_of("cma"),
        "devices": [str(d) for d in jax.devices()],
        "x64": bool(jax.config.jax_enable_x64),
    }


def git_commit() -> dict | None:
    """``{"commit": sha, "dirty": bool}`` of the checkout jaxforce runs from, or ``None`` (no git, not a checkout)."""
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        if sha.returncode != 0:
            return None
        st = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True,
                            text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": sha.stdout.strip(), "dirty": bool(st.stdout.strip()) if st.returncode == 0 else None}


def command_line() -> list[str]:
    """The command as typed: ``["jaxforce", ...]`` from the entry point, ``["python", "-m", MODULE, ...]``
    from ``python -m``, else ``sys.argv`` (a script's)."""
    orig = list(getattr(sys, "orig_argv", ()))
    if "-m" in orig[1:3]:
        return ["python", *orig[orig.index("-m"):]]
    if sys.argv and Path(sys.argv[0]).name == "jaxforce":
        return ["jaxforce", *sys.argv[1:]]
    return list(sys.argv)


def manifest(config: dict, seed: int | None = None, **extra: Any) -> dict:
    """A run manifest: config, seed, versions and devices, git commit, command line, XLA_FLAGS, time."""
    return {
        "config": config,
        "seed": seed,
        "versions": versions(),
        "git": git_commit(),
        "argv": command_line(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **extra,
    }


def ensure_writable_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` if needed and check that it is writable; clear error otherwise."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"output folder {str(p)!r} cannot be created: {exc.strerror or exc}") from None
    if not os.access(p, os.W_OK):
        raise ParameterError(f"output folder {str(p)!r} is not writable")
    return p


def write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, default=_json_default))


def _json_default(o: Any):
    a = np.asarray(o)
    return a.item() if a.ndim == 0 else a.tolist()


def load_membrane(spec: str | os.PathLike):
    """A :class:`~jaxforce.world.Membrane` from a preset name or a JSON/TOML file giving every field.

    Used by every command that takes ``--membrane``. A file missing ``lam``, ``gamma`` or ``nu`` is
    an error naming the field (no silent default).
    """
    from .world.contact import MEMBRANES, Membrane, membrane

    p = Path(spec)
    if p.suffix in (".json", ".toml", ".yaml", ".yml") or p.is_dir():
        data = read_mapping(p, "membrane file")
        return from_dict(Membrane, data.get("membrane", data), where=f"membrane file {p.name}", complete=True)
    if p.exists() and str(spec) not in MEMBRANES:
        raise ParameterError(f"membrane file {str(p)!r} has no .json, .toml or .yaml suffix; allowed: a preset "
                             "('single_layer', 'two_layer') or a file with one of those suffixes")
    return membrane(spec)
