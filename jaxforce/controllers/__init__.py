"""Controllers: one file per law or piece, all with the :class:`~.base.Controller` interface."""

from __future__ import annotations

from .base import ControlAux, Controller, Measurement, Piece, RefSample, make_aux
from .compose import Composed, ComposedState, LearningParams, compose, piece_state
from .feedback import Feedback, FeedbackGains, check_hurwitz, hurwitz, lyapunov_pb
from .mfitsmc import MFITSMC, MFITSMCParams, tde_factor, tde_stable
from .pid_dob import PIDDOB, PIDDOBParams
from .rbfnn import RBFNN, RBFParams, grid_centres
from .registry import ALIASES, controller, controller_names, register
from .signals import FilterParams, Signals
from .smc import SMC, SMCParams
