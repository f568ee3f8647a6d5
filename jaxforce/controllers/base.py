"""The controller interface shared by every law (optax-style pure functions).

A controller is a small frozen, hashable object holding only *structure*
(which pieces it has, which sign function), with pure methods::

    params = ctrl.default_params()
    state = ctrl.init(params)
    u, state, aux = ctrl.step(params, state, meas, ref, Ts)

All filter, integrator, weight and adaptive-gain states live in ``state``.
``aux`` is a :class:`ControlAux` with the same fields for every controller
(zeros where a controller has no such part), so every controller produces the
same trajectory structure.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import jax.numpy as jnp
from jax import Array


class Measurement(NamedTuple):
    """What the control card samples at step k.

    Attributes:
      F: measured force, N.
      x: encoder position, m.
    """

    F: Array
    x: Array


class RefSample(NamedTuple):
    """The reference at step k: ``F_d`` (N) and ``dF_d/dt`` (N/s)."""

    F_d: Array
    dF_d: Array


class ControlAux(NamedTuple):
    """Parts of the control signal and internal quantities, for recording.

    Attributes:
      u_F: feedforward-feedback part, V (eq. 13).
      u_NN: RBFNN part, V (eq. 18).
      u_s: sliding-mode part, V (eq. 25).
      s: sliding variable ``e^T P B`` (eq. 25). No single physical unit: ``e = [e_F, int e_F]``
        mixes N and N s, and ``Q`` (hence ``P``) is given as plain numbers, as in the paper; the
        laws use ``sign(s)`` and ``rho |s|`` (eq. 28).
      rho_hat: adaptive SMC gain, V (eq. 28).
      w_norm: Euclidean norm of the RBFNN weights, V.
      V: ``e^T P e / 2`` with ``e = [e_F, int e_F]`` (eq. 30, first term); mixed units, as ``s``.
      e_norm: ``||e||`` with the same ``e``, taken over its numbers (N and N s).
    """

    u_F: Array
    u_NN: Array
    u_s: Array
    s: Array
    rho_hat: Array
    w_norm: Array
    V: Array
    e_norm: Array


def make_aux(like: Array, **kw: Array) -> ControlAux:
    """A :class:`ControlAux` with the given fields and zeros elsewhere."""
    z = jnp.zeros_like(like)
    return ControlAux(**{f: kw.get(f, z) for f in ControlAux._fields})


class Controller(Protocol):
    """The interface every controller implements (register your own with :func:`jaxforce.register_controller`).

    A controller object holds structure only (frozen, hashable: it is a static
    argument of the jitted loop); parameters and state are pytrees.
    """

    name: str

    def default_params(self) -> Any:
        """The parameter pytree of the hand-tuned defaults."""

    def check(self, params: Any) -> None:
        """Raise :class:`jaxforce.ParameterError` for parameters the controller's static stability test refuses.

        Called by :func:`jaxforce.simulate` on every run, also under ``jit``, ``vmap`` and ``grad``, where the
        leaves are tracers: test only what needs no concrete value (types, static shapes), or skip the value
        test for a tracer (``isinstance(x, jax.core.Tracer)``)."""

    def init(self, params: Any) -> Any:
        """The initial state pytree."""

    def step(
        self, params: Any, state: Any, meas: Measurement, ref: RefSample, Ts: float
    ) -> tuple[Array, Any, ControlAux]:
        """``(u_k [V], new state, aux)`` from the samples of step k."""


def check_params_type(controller: Controller, params: Any, where: str) -> None:
    """Raise :class:`jaxforce.ParameterError` when ``params`` is not the kind of pytree ``controller`` takes
    (the class of its ``default_params()``), e.g. PID+DOB gains given to the proposed controller, instead
    of an ``AttributeError`` deep inside its law. Works on traced leaves (the check is on the class)."""
    import dataclasses

    from ..validation import ParameterError

    want = type(controller.default_params())
    if dataclasses.is_dataclass(want) and not isinstance(params, want):
        raise ParameterError(f"{where}: params are {type(params).__name__}; controller "
                             f"{getattr(controller, 'name', type(controller).__name__)!r} takes {want.__name__} "
                             "(its default_params(); a parameter file names its controller)")


class Piece(Protocol):
    """One term of a composed control law (:func:`jaxforce.controllers.compose.compose`).

    Attributes:
      name: the piece's name (``feedback``, ``rbfnn``, ``smc``).
    """

    name: str

    def check(self, params: Any) -> None: ...

    def init(self, params: Any) -> Any: ...

    def step(self, params: Any, state: Any, ctx: Any, Ts: float) -> tuple[Array, Any, Any, dict[str, Array]]:
        """``(term of u [V], new state, context for the next pieces, ControlAux fields)``."""
