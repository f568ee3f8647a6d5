"""The paper's learning-based controller as a composition of pieces, like ``optax.chain`` (eqs. 13, 18, 24-29).

    u = u_F + u_NN + u_s                                  (eq. 26)

Each piece computes one term of ``u`` and owns its part of the state:

* :class:`~jaxforce.controllers.feedback.Feedback`: ``u_F``, feedforward plus
  PID-type feedback (eq. 13); its state holds ``P`` of ``A^T P + P A = -Q`` for
  the error model (eq. 23) and ``P B``, and it provides the sliding variable
  ``s = e^T P B`` (eq. 25) to the pieces after it;
* :class:`~jaxforce.controllers.rbfnn.RBFNN`: ``u_NN = w^T phi(chi)`` with
  ``w' = kappa s phi`` (eqs. 18, 24); state: the weights ``w``;
* :class:`~jaxforce.controllers.smc.SMC`: ``u_s = rho_hat sign(s)`` with
  ``rho_hat' = Proj(rho_hat, rho |s|)`` (eqs. 25, 28, 29); state: ``rho_hat``.

``compose(Feedback(), RBFNN(), SMC())`` is the proposed controller and
``compose(Feedback(), RBFNN())`` the paper's "w/o SMC". Every piece reads its
own field of the shared :class:`LearningParams` (``gains``, ``rbf``, ``smc``);
the measurement front-end (filtered derivatives and the error integral,
:mod:`.signals`) is shared by all pieces and owned by the composition.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from .._pytree import pytree
from ..validation import ParameterError, check_range
from .base import ControlAux, Measurement, Piece, RefSample, make_aux
from .feedback import FeedbackGains
from .rbfnn import RBFParams
from .signals import FilterParams, FrontState, Signals, front_init, front_update
from .smc import SMCParams


@pytree
class LearningParams:
    """Parameters of a composition of learning pieces (the proposed controller and "w/o SMC").

    Attributes:
      b_hat: nominal electromechanical ratio, N/V (may differ from the plant's ``b``).
      gains: ``mu``, ``alpha``, ``beta`` of ``u_F`` (the feedback piece).
      filters: derivative filter cutoffs of the shared front-end.
      rbf: RBFNN centres, widths, input scaling and learning rate (the RBFNN piece).
      smc: SMC adaptation rate, initial gain, bound, projection margin, boundary layer (the SMC piece).
      q: ``(2,)`` diagonal of ``Q > 0`` in ``A^T P + P A = -Q``.
    """

    b_hat: Array = 0.2  # N/V
    gains: FeedbackGains = FeedbackGains()
    filters: FilterParams = FilterParams()
    rbf: RBFParams = RBFParams()
    smc: SMCParams = SMCParams()
    q: Array = dataclasses.field(default_factory=lambda: np.ones(2))

    def __post_init__(self):
        check_range("LearningParams", "b_hat", self.b_hat, 0.0, lo_open=True)
        check_range("LearningParams", "q", self.q, 0.0, lo_open=True)


class Context(NamedTuple):
    """What a piece sees at step k: the front-end signals, ``e = [e_F, int e_F]`` and ``s``."""

    sig: Signals
    e: Array  # (2,) [N, N s]
    s: Array | None  # sliding variable e^T P B (set by the feedback piece)


class ComposedState(NamedTuple):
    """State of a composed controller: the shared front-end and one state per piece, in order."""

    front: FrontState
    pieces: tuple


@dataclasses.dataclass(frozen=True)
class Composed:
    """A controller made of pieces whose terms are summed (build it with :func:`compose`).

    Attributes:
      pieces: the pieces, in evaluation order (structure only: hashable, static under jit).
      name: the registry name.
    """

    pieces: tuple[Piece, ...]
    name: str = "composed"

    def default_params(self) -> LearningParams:
        return LearningParams()

    def check(self, params: LearningParams) -> None:
        """Each piece's check (the feedback piece: the Hurwitz test of Property 1)."""
        for piece in self.pieces:
            piece.check(params)

    def init(self, params: LearningParams) -> ComposedState:
        dtype = jnp.result_type(params.b_hat, float)
        return ComposedState(front_init(jnp.zeros((), dtype)), tuple(p.init(params) for p in self.pieces))

    def step(self, params: LearningParams, state: ComposedState, meas: Measurement, ref: RefSample, Ts: float
             ) -> tuple[Array, ComposedState, ControlAux]:
        sig, front = front_update(params.filters, state.front, meas, ref, Ts)
        ctx = Context(sig, jnp.stack([sig.e, sig.ie]), None)
        u, new, aux = None, [], {}
        for piece, st in zip(self.pieces, state.pieces):
            term, st, ctx, piece_aux = piece.step(params, st, ctx, Ts)
            u = term if u is None else u + term
            new.append(st)
            aux.update(piece_aux)
        return u, ComposedState(front, tuple(new)), make_aux(u, **aux)

    @property
    def linear(self) -> bool:
        """Is the control law linear in its state (every piece declares ``linear``)?"""
        return all(getattr(p, "linear", False) for p in self.pieces)

    @property
    def piece_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.pieces)


def compose(*pieces: Piece, name: str | None = None) -> Composed:
    """A controller whose control signal is the sum of the pieces' terms (eq. 26 for the proposed one).

    Args:
      *pieces: e.g. ``Feedback(), RBFNN(), SMC()``. A piece that needs the sliding
        variable ``s`` must come after one that provides it (the feedback piece).
      name: registry name (default: the pieces' names joined by ``+``).

    Raises:
      ParameterError: no pieces, or a piece that needs ``s`` before one that provides it.
    """
    if not pieces:
        raise ParameterError("compose: give at least one piece (e.g. Feedback())")
    has_s = False
    for p in pieces:
        if getattr(p, "needs_s", False) and not has_s:
            raise ParameterError(f"compose: piece {p.name!r} needs the sliding variable s; put Feedback() before it")
        has_s = has_s or getattr(p, "provides_s", False)
    return Composed(tuple(pieces), name or "+".join(p.name for p in pieces))


def piece_state(ctrl: Composed, state: ComposedState, piece_name: str) -> Any:
    """The state of the piece called ``piece_name`` (e.g. ``"rbfnn"``) in a composed controller's state."""
    return state.pieces[ctrl.piece_names.index(piece_name)]
