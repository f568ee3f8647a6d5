"""PID on force plus a disturbance observer (the paper's baseline i, after its ref. [3]).

    u_k = u_PID,k + d_hat_k
    u_PID = k_p e + k_i int e + k_d e'                       (front-end signals)
    d_hat = Q(z) [u_{k-1-d} - F_meas,k / b_n] - Q(z) P_n^-1(z) [x_k]

Structure and why it suits this plant
-------------------------------------
* **Position-based (motor-side) observer.** The nominal model is the motor
  alone, ``P_n(s) = b_n / (m_n s^2 + c_n s)`` (``x`` from ``u``), whose
  parameters (m = 0.1 kg, c = 20 N s/m, b = 0.2 N/V) are well known, and whose
  output is the clean encoder (0.1 um). A force-based observer would need a
  nominal model from ``u`` to ``F``, i.e. the Hunt-Crossley stiffness, which is
  unknown and vanishes at every trough of the reference (0 N), exactly where
  the error peaks; and inverting it would pass the 0.5 mN force noise through
  a second derivative.
* **The measured contact force is part of the nominal model** (``F_meas / b_n``
  is subtracted from the input), so the observer estimates only what the
  motor model does not know: friction, Bouc-Wen hysteresis, the dead zone and
  parameter errors. The membrane stays a physical restoring force that the
  PID acts on. An observer that also cancels ``F`` (``cancel_contact=True``)
  turns the loop into an integrator whose force gain vanishes at 0 N; in the
  default world it gives about the same RMSE but a larger MaxAE at 1 Hz.
* **Second-order Butterworth Q-filter at 150 Hz** (the paper's DOB bandwidth).
  Order two is the lowest that makes ``Q P_n^-1`` proper (``P_n`` has relative
  degree two). 150 Hz is far above the reference (<= 1 Hz) and the motor pole
  (``c/m`` = 32 Hz), so friction and hysteresis are rejected over the whole
  band of interest, and below the 500 Hz Nyquist limit. ``Q`` is discretised
  with the Tustin transform pre-warped at 150 Hz, so the discrete ``|Q|`` is
  exactly -3 dB at 150 Hz (tested); the inverse model with the plain Tustin
  transform, exact for slow signals.
* **The one-sample computational delay is in the nominal model**: ``x_k``
  was produced by the input applied over ``[t_{k-1}, t_k)``, i.e. ``u_{k-1-d}``
  with ``d = delay`` (1 in the default world); pairing ``x_k`` with ``u_{k-1}``
  instead would make the observer see the controller's own last step as a
  disturbance.

``ControlAux`` has no disturbance field, so the estimate is not recorded;
``u_F`` carries the PID part and ``u_NN = u_s = 0``.

References:
  Paper section IV baseline (i); K. Ohnishi et al., "Motion control for
  advanced mechatronics", IEEE/ASME TMech 1996 (DOB structure).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from .._pytree import pytree
from ..validation import check_int, check_range
from .base import ControlAux, Measurement, RefSample, make_aux
from .signals import FilterParams, FrontState, front_init, front_update


@pytree
class PIDDOBParams:
    """Parameters of PID + DOB (defaults hand-tuned on the default world, see ``docs/baselines.md``).

    Attributes:
      kp: proportional gain, V/N.
      ki: integral gain, V/(N s).
      kd: derivative gain, V s/N.
      m_n: nominal moving mass, kg.
      c_n: nominal viscous damping, N s/m.
      b_n: nominal electromechanical ratio, N/V.
      f_q: Q-filter cutoff (-3 dB), Hz.
      zeta_q: Q-filter damping (1/sqrt(2): Butterworth).
      filters: front-end derivative filter cutoffs.
    """

    kp: Array = 50.0  # V/N
    ki: Array = 2500.0  # V/(N s)
    kd: Array = 0.05  # V s/N
    m_n: Array = 0.1  # kg
    c_n: Array = 20.0  # N s/m
    b_n: Array = 0.2  # N/V
    f_q: Array = 150.0  # Hz
    zeta_q: Array = 0.7071067811865476  # -
    filters: FilterParams = FilterParams()

    def __post_init__(self):
        check_range("PIDDOBParams", "kp", self.kp, 0.0, 1e6)
        check_range("PIDDOBParams", "ki", self.ki, 0.0, 1e9)
        check_range("PIDDOBParams", "kd", self.kd, 0.0, 1e3)
        check_range("PIDDOBParams", "m_n", self.m_n, 0.0, lo_open=True)
        check_range("PIDDOBParams", "c_n", self.c_n, 0.0)
        check_range("PIDDOBParams", "b_n", self.b_n, 0.0, lo_open=True)
        check_range("PIDDOBParams", "f_q", self.f_q, 0.0, 1e5, lo_open=True)
        check_range("PIDDOBParams", "zeta_q", self.zeta_q, 0.0, 10.0, lo_open=True)


class Biquad(NamedTuple):
    """A second-order section ``(b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)``."""

    b: Array  # (3,)
    a: Array  # (2,) a1, a2


def _tustin_den(wq: Array, zeta: Array, K: Array) -> tuple[Array, Array, Array]:
    return K**2 + 2.0 * zeta * wq * K + wq**2, 2.0 * wq**2 - 2.0 * K**2, K**2 - 2.0 * zeta * wq * K + wq**2


def _prewarp(f_q: Array, Ts: float) -> tuple[Array, Array]:
    wq = 2.0 * jnp.pi * f_q
    return wq, wq / jnp.tan(wq * Ts / 2.0)


def q_filter(p: PIDDOBParams, Ts: float) -> Biquad:
    """``Q(z)``: ``wq^2 / (s^2 + 2 zeta wq s + wq^2)``, Tustin pre-warped at ``f_q``."""
    wq, K = _prewarp(p.f_q, Ts)
    a0, a1, a2 = _tustin_den(wq, p.zeta_q, K)
    b = wq**2 * jnp.stack([1.0 + 0.0 * K, 2.0 + 0.0 * K, 1.0 + 0.0 * K]) / a0
    return Biquad(b, jnp.stack([a1, a2]) / a0)


def q_inverse_model(p: PIDDOBParams, Ts: float) -> Biquad:
    """``Q(z) P_n^-1(z)``, V per m: the pre-warped ``Q`` times the plain Tustin image of ``(m_n s^2 + c_n s) / b_n``.

    The inverse model uses ``s = (2/Ts)(z-1)/(z+1)`` without pre-warping, so
    that it is exact for ramps and slow signals (a pre-warped differentiator
    would be 7.5 % off at DC for 150 Hz); its ``(z+1)^2`` denominator cancels
    the numerator of ``Q``, leaving one biquad.
    """
    wq, K = _prewarp(p.f_q, Ts)
    a0, a1, a2 = _tustin_den(wq, p.zeta_q, K)
    K0 = 2.0 / Ts
    mK2, cK = p.m_n * K0**2, p.c_n * K0
    b = (wq**2 / p.b_n) * jnp.stack([mK2 + cK, -2.0 * mK2, mK2 - cK]) / a0
    return Biquad(b, jnp.stack([a1, a2]) / a0)


def biquad_response(f: Biquad, freq: Array, Ts: float) -> Array:
    """Complex frequency response of ``f`` at ``freq`` Hz (``z = exp(j 2 pi f Ts)``)."""
    zi = jnp.exp(-2j * jnp.pi * jnp.asarray(freq) * Ts)
    return (f.b[0] + f.b[1] * zi + f.b[2] * zi**2) / (1.0 + f.a[0] * zi + f.a[1] * zi**2)


def biquad_step(f: Biquad, st: Array, x: Array) -> tuple[Array, Array]:
    """One sample of the transposed direct form II; ``st`` is ``(2,)``."""
    y = f.b[0] * x + st[0]
    s0 = f.b[1] * x - f.a[0] * y + st[1]
    s1 = f.b[2] * x - f.a[1] * y
    return y, jnp.stack([s0, s1])


class PIDDOBState(NamedTuple):
    """Controller state.

    Attributes:
      front: derivative filters and the error integral.
      q_u: ``(2,)`` state of ``Q`` acting on the nominal input, V.
      q_x: ``(2,)`` state of ``Q P_n^-1`` acting on the position, V.
      u_hist: ``(1 + delay,)`` past commands ``u_{k-1}, ..., u_{k-1-delay}``, V.
    """

    front: FrontState
    q_u: Array
    q_x: Array
    u_hist: Array


@dataclasses.dataclass(frozen=True)
class PIDDOB:
    """PID + DOB; structure only.

    Attributes:
      delay: computational delay of the nominal model, samples (match the world's).
      cancel_contact: also estimate and cancel the contact force (the observer
        then ignores ``F_meas``); off by default, see the module docstring.
    """

    delay: int = 1
    cancel_contact: bool = False
    name: str = "pid_dob"
    linear = True  # PID, Q-filters and the nominal inverse model are linear in the state

    def __post_init__(self):
        check_int("PIDDOB", "delay", self.delay, 0, 100)

    def default_params(self) -> PIDDOBParams:
        return PIDDOBParams()

    def check(self, p: PIDDOBParams) -> None:
        """Refuse a Q-filter at or above the 500 Hz Nyquist frequency of 1 ms sampling (the Tustin map folds)."""
        check_range("PIDDOBParams", "f_q", p.f_q, 0.0, 500.0, lo_open=True, hi_open=True)

    def init(self, p: PIDDOBParams) -> PIDDOBState:
        z = jnp.zeros((), jnp.result_type(p.kp, float))
        return PIDDOBState(front_init(z), jnp.zeros(2, z.dtype), jnp.zeros(2, z.dtype), jnp.zeros(1 + self.delay, z.dtype))

    def step(
        self, p: PIDDOBParams, st: PIDDOBState, meas: Measurement, ref: RefSample, Ts: float
    ) -> tuple[Array, PIDDOBState, ControlAux]:
        sig, front = front_update(p.filters, st.front, meas, ref, Ts)
        u_pid = p.kp * sig.e + p.ki * sig.ie + p.kd * sig.de
        # Input that produced x_k (applied over [t_{k-1}, t_k)), minus what the
        # measured contact force explains.
        u_nom = st.u_hist[-1] if self.cancel_contact else st.u_hist[-1] - meas.F / p.b_n
        qu, s_u = biquad_step(q_filter(p, Ts), st.q_u, u_nom)
        qx, s_x = biquad_step(q_inverse_model(p, Ts), st.q_x, meas.x)
        d_hat = qu - qx
        u = u_pid + d_hat
        u_hist = jnp.concatenate([u[None], st.u_hist[:-1]])
        aux = make_aux(u, u_F=u_pid)
        return u, PIDDOBState(front, s_u, s_x, u_hist), aux
