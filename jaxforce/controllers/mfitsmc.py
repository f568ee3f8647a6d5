"""Model-free fast integral terminal sliding-mode control with time-delay estimation (baseline ii).

After the paper's ref. [27] (fast integral terminal sliding mode + TDE), on a
first-order *ultra-local model* of the force,

    F' = g_bar u + H,                                     (H: everything else, unknown)

with the constant nominal input gain ``g_bar`` (N/s per V) the only design
knowledge. Why first order: the Hunt-Crossley damping term ``gamma xp^nu x'``
feeds ``x''`` -- hence ``u`` -- straight into ``F'``, so the force has relative
degree one in ``u``; a second-order model would need ``F''`` from a sensor with
0.5 mN noise at 1 kHz, which no filter leaves usable.

Time-delay estimation (one sample, ``L = Ts``) from the controller's own
previous command and the filtered force derivative of its front-end::

    H_hat_k = F'_k - g_bar u_{k-1}

Fast integral terminal sliding variable (``e = F_d - F_meas``, ``0 < gamma_e < 1``,
``sig^a(y) = |y|^a sign(y)``)::

    s = e + int_0^t (k1 e + k2 sig^gamma_e(e)) dt

so that on ``s = 0`` the error obeys ``e' = -k1 e - k2 sig^gamma_e(e)``: the
linear term dominates far away, the fractional one near zero (finite time).
The reaching law is the fast terminal one, ``s' = -K1 s - K2 sig^gamma_s(s)``
(continuous: no chattering from a bare sign). Setting ``s' = e' + k1 e + k2
sig^gamma_e(e)`` with ``e' = F_d' - g_bar u - H`` and ``H -> H_hat`` gives::

    u_k = u_{k-1} + g_bar^-1 [ F_d'_k - F'_k + k1 e + k2 sig^gamma_e(e) + K1 s + K2 sig^gamma_s(s) ]

clipped to ``+-u_max`` (the drive saturates; the clip keeps ``u_{k-1}`` honest).

TDE stability: with the true (local) input gain ``g`` the estimation error
contracts by ``1 - g / g_bar`` per sample, so it needs ``|1 - g_bar^-1 g| < 1``
for every ``g`` the plant takes, i.e. ``0 < g < 2 g_bar``. Here ``g`` is not
constant: from ``F' = (dF/dx) x' + gamma xp^nu x''`` the direct part is
``g ~ (gamma / lambda) (b / m) F`` (about 60 F N/s/V for the default
membranes), so it grows with the force and *vanishes at 0 N*, where
``1 - g / g_bar -> 1`` and the estimate stops converging -- the paper's
explanation for MFITSMC's large errors after the reference's troughs.
:func:`tde_factor` computes the factor and :meth:`MFITSMC.check` refuses
``g_bar <= g_max / 2``.

References:
  Paper section IV baseline (ii) and its ref. [27]; K. Youcef-Toumi and O. Ito,
  "A time delay controller for systems with unknown dynamics", ASME JDSMC
  1990 (TDE); X. Yu and Z. Man, "Fast terminal sliding-mode control design for
  nonlinear dynamical systems", IEEE TCAS-I 2002 (fast terminal reaching law).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from .._pytree import pytree
from ..world.contact import safe_pow
from ..validation import ParameterError, _concrete, check_range
from .base import ControlAux, Measurement, RefSample, make_aux
from .signals import FilterParams, FrontState, front_init, front_update


@pytree
class MFITSMCParams:
    """Parameters of MFITSMC (defaults hand-tuned on the default world, see ``docs/baselines.md``).

    Attributes:
      g_bar: nominal input gain of the ultra-local model ``F' = g_bar u + H``, N/(s V).
      g_max: largest input gain the plant is expected to take, N/(s V) (for the
        TDE check only; default: the direct gain ``(gamma/lambda)(b/m) F`` at the
        0.2 N peak on either default membrane, 30 s/m * 2 N/(V kg) * 0.2 N = 12).
      k1: linear gain of the integral surface, 1/s.
      k2: fractional gain of the integral surface, N^(1 - gamma_e)/s.
      gamma_e: exponent of the surface, in (0, 1).
      K1: linear reaching gain, 1/s.
      K2: fractional reaching gain, N^(1 - gamma_s)/s (``s`` is in N).
      gamma_s: exponent of the reaching law, in (0, 1).
      u_max: command clip, V.
      filters: front-end derivative filter cutoffs.
    """

    g_bar: Array = 10.0  # N/(s V)
    g_max: Array = 12.0  # N/(s V)
    k1: Array = 50.0  # 1/s
    k2: Array = 1.0  # N^(1-gamma_e)/s
    gamma_e: Array = 0.5  # -
    K1: Array = 1.0  # 1/s
    K2: Array = 0.1  # N^(1-gamma_s)/s
    gamma_s: Array = 0.5  # -
    u_max: Array = 10.0  # V
    filters: FilterParams = FilterParams(fc_F=60.0)

    def __post_init__(self):
        check_range("MFITSMCParams", "g_bar", self.g_bar, 0.0, 1e9, lo_open=True)
        check_range("MFITSMCParams", "g_max", self.g_max, 0.0, 1e9, lo_open=True)  # a plant with input gain
        check_range("MFITSMCParams", "k1", self.k1, 0.0, 1e6)
        check_range("MFITSMCParams", "k2", self.k2, 0.0, 1e6)
        check_range("MFITSMCParams", "gamma_e", self.gamma_e, 0.0, 1.0, lo_open=True, hi_open=True)
        check_range("MFITSMCParams", "K1", self.K1, 0.0, 1e6)
        check_range("MFITSMCParams", "K2", self.K2, 0.0, 1e6)
        check_range("MFITSMCParams", "gamma_s", self.gamma_s, 0.0, 1.0, lo_open=True, hi_open=True)
        check_range("MFITSMCParams", "u_max", self.u_max, 0.0, lo_open=True)


def tde_factor(g_bar: Array, g: Array) -> Array:
    """``|1 - g_bar^-1 g|``: the per-sample contraction of the time-delay-estimation error; stable iff < 1.

    Args:
      g_bar: the controller's constant nominal input gain (MFITSMC's ``g_bar``), N/s per V.
      g: the plant's actual input gain, N/s per V; scalars or arrays (broadcast).

    Returns:
      the contraction factor, dimensionless, of the broadcast shape.
    """
    return jnp.abs(1.0 - jnp.asarray(g) / jnp.asarray(g_bar))


def tde_stable(p: MFITSMCParams) -> bool:
    """Whether ``|1 - g / g_bar| < 1`` for every plant gain ``g`` in ``(0, g_max]``.

    The factor is largest at one of the ends of the interval; at ``g -> 0`` it
    tends to 1 from below for any ``g_bar > 0``, so the binding end is ``g_max``:
    the condition is ``g_max < 2 g_bar``.
    """
    gb, gm = _concrete(p.g_bar), _concrete(p.g_max)
    if gb is None or gm is None:
        raise TypeError("tde_stable needs concrete parameters")
    return bool(np.all(np.asarray(tde_factor(gb, gm)) < 1.0))


def sig(y: Array, a: Array) -> Array:
    """``|y|^a sign(y)``, with a zero (and finite gradient) at ``y = 0`` (double where)."""
    return safe_pow(jnp.abs(y), a) * jnp.sign(y)


class MFITSMCState(NamedTuple):
    """Controller state.

    Attributes:
      front: derivative filters and the error integral (unused: the surface
        integral has its own nonlinear integrand).
      z: ``int (k1 e + k2 sig^gamma_e(e)) dt``, N.
      u_prev: previous command ``u_{k-1}``, V.
    """

    front: FrontState
    z: Array
    u_prev: Array


@dataclasses.dataclass(frozen=True)
class MFITSMC:
    """MFITSMC; structure only."""

    name: str = "mfitsmc"

    def default_params(self) -> MFITSMCParams:
        return MFITSMCParams()

    def check(self, p: MFITSMCParams) -> None:
        """Raise :class:`ParameterError` if the TDE condition fails for some ``g`` in ``(0, g_max]``."""
        gb, gm = _concrete(p.g_bar), _concrete(p.g_max)
        if gb is None or gm is None:
            return
        f = np.abs(1.0 - np.asarray(gm, float) / np.asarray(gb, float))  # tde_factor in NumPy: works inside a jit trace
        if np.any(f >= 1.0):
            bad = float(np.ravel(gb * np.ones_like(f))[np.argmax(np.ravel(f))])
            raise ParameterError(
                f"MFITSMCParams.g_bar = {bad:g} fails the TDE condition |1 - g/g_bar| < 1 for g up to "
                f"g_max = {float(np.max(gm)):g} N/(s V); allowed range g_bar > g_max / 2"
            )

    def init(self, p: MFITSMCParams) -> MFITSMCState:
        z = jnp.zeros((), jnp.result_type(p.g_bar, float))
        return MFITSMCState(front_init(z), z, z)

    def step(
        self, p: MFITSMCParams, st: MFITSMCState, meas: Measurement, ref: RefSample, Ts: float
    ) -> tuple[Array, MFITSMCState, ControlAux]:
        sg, front = front_update(p.filters, st.front, meas, ref, Ts)
        e = sg.e
        z = st.z + Ts * (p.k1 * e + p.k2 * sig(e, p.gamma_e))
        s = e + z
        v = p.k1 * e + p.k2 * sig(e, p.gamma_e) + p.K1 * s + p.K2 * sig(s, p.gamma_s)
        u = jnp.clip(st.u_prev + (sg.de + v) / p.g_bar, -p.u_max, p.u_max)
        aux = make_aux(u, u_F=u, s=s)
        return u, MFITSMCState(front, z, u), aux
