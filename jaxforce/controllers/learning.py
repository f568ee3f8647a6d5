"""The paper's learning-based controller as a composition of pieces (eqs. 13, 18, 24-29).

    u = u_F + u_NN + u_s                                  (eq. 26)

* ``u_F``: feedforward plus PID-type feedback (eq. 13), :mod:`.feedback`;
* ``u_NN = w^T phi(chi)`` with ``w' = kappa s phi`` (eqs. 18, 24), :mod:`.rbfnn`;
* ``u_s = rho_hat sign(s)`` with ``rho_hat' = Proj(rho_hat, rho |s|)`` (eqs. 25, 28, 29), :mod:`.smc`;

with the sliding variable ``s = e^T P B``, ``e = [e_F, int e_F]``, and ``P`` the
solution of ``A^T P + P A = -Q`` for the error model (eq. 23), solved once in
:meth:`LearningController.init` (differentiable in the gains). "w/o SMC" is the
same composition without the SMC piece (``use_smc=False``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from .._pytree import pytree
from .lyapunov import solve_lyapunov
from ..validation import check_range
from .base import ControlAux, Measurement, RefSample, make_aux
from .feedback import FeedbackGains, error_model, u_feedback
from .rbfnn import RBFParams, step as rbf_step
from .signals import FilterParams, FrontState, front_init, front_update
from .smc import SMCParams, smc_step


@pytree
class LearningParams:
    """Parameters of the proposed controller (and of "w/o SMC").

    Attributes:
      b_hat: nominal electromechanical ratio, N/V (may differ from the plant's ``b``).
      gains: ``mu``, ``alpha``, ``beta`` of ``u_F``.
      filters: derivative filter cutoffs.
      rbf: RBFNN centres, widths, input scaling and learning rate.
      smc: SMC adaptation rate, initial gain, bound, projection margin, boundary layer.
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


class LearningState(NamedTuple):
    """Controller state.

    Attributes:
      front: derivative filters and the error integral.
      w: RBFNN weight estimate, ``(n + 1,)`` V.
      rho_hat: adaptive SMC gain, V.
      P: ``(2, 2)`` Lyapunov solution (constant, derived from the gains).
      PB: ``(2,)`` ``P B`` so that ``s = e . PB``.
    """

    front: FrontState
    w: Array
    rho_hat: Array
    P: Array
    PB: Array


def lyapunov_pb(p: LearningParams) -> tuple[Array, Array]:
    """``P`` and ``P B`` for the error model of the current gains."""
    A, B = error_model(p.gains, p.b_hat)
    Q = jnp.diag(jnp.asarray(p.q, dtype=A.dtype))
    P = solve_lyapunov(A, Q)
    return P, P @ B


@dataclasses.dataclass(frozen=True)
class LearningController:
    """The learning-based force controller; structure only (hashable, static under jit).

    Attributes:
      use_nn: include the RBFNN piece.
      use_smc: include the SMC piece (False: the paper's "w/o SMC").
    """

    use_nn: bool = True
    use_smc: bool = True

    @property
    def name(self) -> str:
        if self.use_nn and self.use_smc:
            return "proposed"
        if self.use_nn:
            return "wo_smc"
        return "feedback" if not self.use_smc else "feedback_smc"

    def default_params(self) -> LearningParams:
        return default_learning_params()

    def check(self, p: LearningParams) -> None:
        """Refuse gains that fail the Hurwitz test of Property 1 (``ParameterError``)."""
        from ..analysis.stability import check_hurwitz

        check_hurwitz(p.gains)

    def init(self, p: LearningParams) -> LearningState:
        P, PB = lyapunov_pb(p)
        n = p.rbf.n_weights
        w = jnp.zeros((n,), dtype=P.dtype)
        rho = jnp.asarray(p.smc.rho0, dtype=P.dtype)
        return LearningState(front_init(jnp.zeros((), P.dtype)), w, rho, P, PB)

    def step(
        self, p: LearningParams, st: LearningState, meas: Measurement, ref: RefSample, Ts: float
    ) -> tuple[Array, LearningState, ControlAux]:
        sig, front = front_update(p.filters, st.front, meas, ref, Ts)
        ev = jnp.stack([sig.e, sig.ie])
        s = ev @ st.PB
        u_F = u_feedback(p.gains, p.b_hat, sig)
        u = u_F
        w, rho_hat = st.w, st.rho_hat
        zero = jnp.zeros_like(u_F)
        u_NN = u_s = zero
        if self.use_nn:
            u_NN, w = rbf_step(p.rbf, w, jnp.stack([sig.x, sig.dx, sig.dF]), s, Ts)
            u = u + u_NN
        if self.use_smc:
            u_s, rho_hat = smc_step(p.smc, rho_hat, s, Ts)
            u = u + u_s
        aux = make_aux(
            u_F,
            u_F=u_F,
            u_NN=u_NN,
            u_s=u_s,
            s=s,
            rho_hat=st.rho_hat if self.use_smc else zero,
            w_norm=jnp.sqrt(jnp.sum(jnp.square(st.w))) if self.use_nn else zero,
            V=0.5 * ev @ st.P @ ev,
            e_norm=jnp.sqrt(jnp.sum(jnp.square(ev))),
        )
        return u, LearningState(front, w, rho_hat, st.P, st.PB), aux


def default_learning_params() -> LearningParams:
    """Hand-tuned defaults for the default world (see ``docs/tuning-defaults.md``)."""
    return LearningParams()
