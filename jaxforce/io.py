"""Files: controller parameter files, run manifests, trajectories.

A parameter file is JSON::

    {"controller": "proposed", "params": {... nested fields ...}}

(TOML with the same layout is read too). ``simulate``, ``sweep``, ``experiment``
and ``tune`` accept it with ``--params``; ``tune`` writes it.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, Any, Callable

import numpy as np

from ._pytree import from_dict, to_dict
from .validation import ParameterError


def read_mapping(path: str | os.PathLike, what: str = "file") -> dict:
    """Read a JSON or TOML file (by suffix; JSON otherwise) into a dict.

    Raises:
      ParameterError: naming ``what`` and the path when the file cannot be read or parsed.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ParameterError(f"{what} {str(p)!r} cannot be read: {exc.strerror or exc}") from None
    try:
        if p.suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except Exception as exc:  # json.JSONDecodeError, tomllib.TOMLDecodeError
        kind = "TOML" if p.suffix == ".toml" else "JSON"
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
        return name, path
    return None, spec


def load_params_spec(spec: str | os.PathLike) -> tuple[str, Any, str]:
    """:func:`load_params` for a ``[NAME=]FILE`` argument; returns ``(controller name, params, path)``."""
    name, path = split_params_spec(spec)
    got, params = load_params(path, expect=name)
    return got, params, path


def load_params(path: str | os.PathLike, expect: str | None = None) -> tuple[str, Any]:
    """Read a parameter file; returns ``(controller name, params)``.

    Args:
      path: JSON or TOML file.
      expect: if given, the controller the caller needs; a file for another
        controller is refused with a clear error.

    Raises:
      ParameterError: unreadable file, unknown controller, wrong controller,
        unknown or out-of-range fields.
    """
    from .controllers import controller

    p = Path(path)
    data = read_mapping(p, "parameter file")
    if "controller" not in data or "params" not in data:
        raise ParameterError(f"parameter file {str(p)!r} must have the keys 'controller' and 'params'")
    name = data["controller"]
    ctrl = controller(name)
    if expect is not None and controller(expect) is not ctrl:
        raise ParameterError(f"parameter file {str(p)!r} is for controller {name!r}, not {expect!r}")
    params = from_dict(type(ctrl.default_params()), data["params"], where=f"{p.name}:params")
    return ctrl.name, params


def params_to_json(name: str, params: Any, **extra: Any) -> dict:
    return {"controller": name, "params": to_dict(params), **extra}


def atomic_write(path: str | os.PathLike, write: Callable[[IO], None], binary: bool = False) -> None:
    """Write a file atomically: ``write(f)`` fills a temp file in the same folder, which is
    fsynced and renamed over ``path``. A crash leaves either the old file or the new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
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


def atomic_savez(path: str | os.PathLike, **arrays: Any) -> None:
    """``numpy.savez`` to ``path`` atomically."""
    atomic_write(path, lambda f: np.savez(f, **arrays), binary=True)


def save_params(path: str | os.PathLike, name: str, params: Any, **extra: Any) -> None:
    """Write a parameter file that :func:`load_params` reads."""
    atomic_write_text(path, json.dumps(params_to_json(name, params, **extra), indent=2))


def versions() -> dict[str, str]:
    """Versions of Python, jaxforce and the numerical stack, and the JAX devices."""
    import jax
    import jaxlib
    import optax

    from . import __version__

    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "jaxforce": __version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
        "devices": [str(d) for d in jax.devices()],
        "x64": bool(jax.config.jax_enable_x64),
    }


def manifest(config: dict, seed: int | None = None, **extra: Any) -> dict:
    """A run manifest: config, seed, versions, time."""
    return {
        "config": config,
        "seed": seed,
        "versions": versions(),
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
