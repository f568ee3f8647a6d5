"""The public controller registry: names to controller objects.

Register your own controller (any object implementing
:class:`jaxforce.controllers.base.Controller`) once, and every command and
library function that takes a controller name accepts it::

    jaxforce.register_controller("mine", MyController())
    jaxforce.simulate(jaxforce.controller("mine"), ...)
"""

from __future__ import annotations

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


def controller(name: str) -> Controller:
    """The controller registered as ``name`` (``proposed``, ``wo_smc``, ``pid_dob``, ``mfitsmc``, or yours)."""
    key = ALIASES.get(name.lower(), name.lower()) if isinstance(name, str) else name
    if key not in _REGISTRY:
        raise ParameterError(f"controller {name!r} is unknown; allowed: {sorted(_REGISTRY)}")
    return _REGISTRY[key]


def controller_names() -> list[str]:
    """The registered names, sorted."""
    return sorted(_REGISTRY)
