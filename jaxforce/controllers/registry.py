"""The public controller registry: names to controller objects.

Register your own controller (any object implementing
:class:`jaxforce.controllers.base.Controller`) once, and every command and
library function that takes a controller name accepts it::

    jaxforce.register_controller("mine", MyController())
    jaxforce.simulate(jaxforce.controller("mine"), ...)

The ``jaxforce`` command runs in its own process, so it finds your controller as a
plugin (:func:`load_plugins`, the first time a name is not found): a module named in
the environment variable ``JAXFORCE_PLUGINS`` (comma-separated, imported; it calls
``register_controller``), or an installed package's entry point in the group
``jaxforce.controllers`` (its name is the controller's, its object the controller)::

    JAXFORCE_PLUGINS=my_controllers jaxforce simulate --controller mine
"""

from __future__ import annotations

import importlib
import os
from importlib import metadata

from ..validation import ParameterError
from .base import Controller
from .compose import compose
from .feedback import Feedback
from .mfitsmc import MFITSMC
from .pid_dob import PIDDOB
from .rbfnn import RBFNN
from .smc import SMC

_REGISTRY: dict[str, Controller] = {
    "proposed": compose(Feedback(), RBFNN(), SMC(), name="proposed"),
    "wo_smc": compose(Feedback(), RBFNN(), name="wo_smc"),
    "pid_dob": PIDDOB(),
    "mfitsmc": MFITSMC(),
}
ALIASES = {"w/o_smc": "wo_smc", "w/o smc": "wo_smc", "without_smc": "wo_smc"}
_REQUIRED = ("name", "default_params", "check", "init", "step")


def register(name: str, ctrl: Controller, *, overwrite: bool = False) -> None:
    """Add a controller under ``name`` (lower case).

    Raises:
      ParameterError: ``ctrl`` lacks a method of the Controller protocol, is not
        hashable (it is a static argument of the jitted loop), or ``name`` is
        taken and ``overwrite`` is False.
    """
    key = name.lower()
    missing = [m for m in _REQUIRED if not hasattr(ctrl, m)]
    if missing:
        raise ParameterError(f"register: controller {name!r} lacks {missing} of the Controller protocol")
    try:
        hash(ctrl)
    except TypeError:
        raise ParameterError(f"register: controller {name!r} must be hashable (a frozen dataclass)") from None
    if key in _REGISTRY and not overwrite:
        raise ParameterError(f"register: a controller named {name!r} exists; pass overwrite=True to replace it")
    _REGISTRY[key] = ctrl


PLUGINS_ENV = "JAXFORCE_PLUGINS"
ENTRY_POINTS = "jaxforce.controllers"
_loaded: set[str] = set()


def load_plugins() -> None:
    """Import the modules of ``$JAXFORCE_PLUGINS`` and register the ``jaxforce.controllers`` entry points,
    each once per process (a name already registered is left as it is).

    Raises:
      ParameterError: a plugin that cannot be imported or loaded, naming it and the error.
    """
    for mod in (m.strip() for m in os.environ.get(PLUGINS_ENV, "").split(",")):
        if mod and mod not in _loaded:
            _loaded.add(mod)
            try:
                importlib.import_module(mod)
            except Exception as exc:
                raise ParameterError(f"{PLUGINS_ENV}: module {mod!r} cannot be imported "
                                     f"({type(exc).__name__}: {exc})") from None
    for ep in metadata.entry_points(group=ENTRY_POINTS):
        if f"ep:{ep.name}" in _loaded:
            continue
        _loaded.add(f"ep:{ep.name}")
        try:
            obj = ep.load()
        except Exception as exc:
            raise ParameterError(f"entry point {ep.name!r} ({ep.value}) of group {ENTRY_POINTS!r} cannot be loaded "
                                 f"({type(exc).__name__}: {exc})") from None
        if ep.name.lower() not in _REGISTRY:
            register(ep.name, obj() if isinstance(obj, type) else obj)


def controller(name: str) -> Controller:
    """The controller registered as ``name`` (``proposed``, ``wo_smc``, ``pid_dob``, ``mfitsmc``, or yours,
    registered in this process or found as a plugin: :func:`load_plugins`), case-insensitive.

    Raises:
      ParameterError: an unknown name (listing the known ones), or a plugin that cannot be loaded.
    """
    key = ALIASES.get(name.lower(), name.lower()) if isinstance(name, str) else name
    if key not in _REGISTRY:
        load_plugins()
    if key not in _REGISTRY:
        raise ParameterError(f"controller {name!r} is unknown; allowed: {sorted(_REGISTRY)} (your own: "
                             f"register_controller, or a plugin module in ${PLUGINS_ENV})")
    return _REGISTRY[key]


def controller_names() -> list[str]:
    """The registered names, plugins included, sorted."""
    load_plugins()
    return sorted(_REGISTRY)
