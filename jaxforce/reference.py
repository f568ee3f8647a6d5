"""Force references ``F_d(t)`` and their time derivatives (spec section 4)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import Array

from ._pytree import pytree, static_field
from .validation import ParameterError, check_choice, check_range

REFERENCE_KINDS = ("sinusoid", "step", "ramp", "chirp")


@pytree
class Reference:
    """A force reference.

    * ``sinusoid`` (the paper's): ``offset + peak/2 (1 - cos(2 pi freq t))``;
    * ``step``: ``offset + peak`` for ``t >= t0``;
    * ``ramp``: from ``offset`` to ``offset + peak`` over ``[t0, t0 + rise]``;
    * ``chirp``: like the sinusoid with frequency swept linearly from ``freq``
      to ``freq_end`` over ``sweep`` seconds.

    Attributes:
      peak: peak-to-trough amplitude, N (0.2 N in the paper).
      freq: frequency, Hz.
      offset: preload ``F_pre``, N (0 in the paper: the trough touches 0 N).
      t0: start time of step/ramp, s.
      rise: ramp duration, s.
      freq_end: chirp end frequency, Hz.
      sweep: chirp sweep duration, s.
      kind: one of ``sinusoid``, ``step``, ``ramp``, ``chirp`` (structure).
    """

    peak: Array = 0.2  # N
    freq: Array = 0.5  # Hz
    offset: Array = 0.0  # N
    t0: Array = 0.0  # s
    rise: Array = 1.0  # s
    freq_end: Array = 2.0  # Hz
    sweep: Array = 5.0  # s
    kind: str = static_field("sinusoid")

    def __post_init__(self):
        check_choice("Reference", "kind", self.kind, REFERENCE_KINDS)
        check_range("Reference", "peak", self.peak, 0.0, 10.0)
        check_range("Reference", "freq", self.freq, 0.0, 1e3)
        check_range("Reference", "offset", self.offset, 0.0, 10.0)
        check_range("Reference", "t0", self.t0, 0.0)
        check_range("Reference", "rise", self.rise, 0.0, lo_open=True)
        check_range("Reference", "freq_end", self.freq_end, 0.0, 1e3)
        check_range("Reference", "sweep", self.sweep, 0.0, lo_open=True)


def sinusoid(freq: float = 0.5, peak: float = 0.2, offset: float = 0.0) -> Reference:
    """The paper's reference ``offset + peak/2 (1 - cos(2 pi f t))``, N.

    Args:
      freq: ``f``, Hz.
      peak: the largest force above ``offset``, N (the paper's 0.2 N).
      offset: a preload ``F_pre`` added everywhere, N.
    """
    return Reference(peak=peak, freq=freq, offset=offset, kind="sinusoid")


def evaluate(ref: Reference, t: Array) -> tuple[Array, Array]:
    """``(F_d, dF_d/dt)`` at time ``t`` s, in N and N/s."""
    half = 0.5 * ref.peak
    if ref.kind == "sinusoid":
        w = 2.0 * jnp.pi * ref.freq
        return ref.offset + half * (1.0 - jnp.cos(w * t)), half * w * jnp.sin(w * t)
    if ref.kind == "step":
        on = t >= ref.t0
        return ref.offset + jnp.where(on, ref.peak, 0.0), jnp.zeros_like(t)
    if ref.kind == "ramp":
        r = (t - ref.t0) / ref.rise
        inside = (r >= 0.0) & (r <= 1.0)
        return ref.offset + ref.peak * jnp.clip(r, 0.0, 1.0), jnp.where(inside, ref.peak / ref.rise, 0.0)
    # chirp: phase = 2 pi (f0 t + (f1 - f0) t^2 / (2 T)), frequency held after the sweep
    tc = jnp.minimum(t, ref.sweep)
    k = (ref.freq_end - ref.freq) / ref.sweep
    phase = 2.0 * jnp.pi * (ref.freq * tc + 0.5 * k * tc**2 + (ref.freq + k * tc) * (t - tc))
    inst = 2.0 * jnp.pi * (ref.freq + k * tc)
    return ref.offset + half * (1.0 - jnp.cos(phase)), half * inst * jnp.sin(phase)


def paper_duration(freq: float) -> float:
    """The paper's run length, s: 10 s at 0.2 Hz (and below), 5 s at 0.5 and 1 Hz."""
    return 10.0 if float(freq) <= 0.2 + 1e-12 else 5.0


def describe(ref: Reference) -> str:
    """A one-line label with units, e.g. ``sinusoid 0.5 Hz, 0.2 N peak`` or ``step 0.2 N at 0 s``."""
    f = lambda a: f"{float(np.asarray(a)):g}"
    if ref.kind == "sinusoid":
        text = f"sinusoid {f(ref.freq)} Hz, {f(ref.peak)} N peak"
    elif ref.kind == "step":
        text = f"step {f(ref.peak)} N at {f(ref.t0)} s"
    elif ref.kind == "ramp":
        text = f"ramp {f(ref.peak)} N over {f(ref.rise)} s from {f(ref.t0)} s"
    else:
        text = f"chirp {f(ref.freq)}-{f(ref.freq_end)} Hz over {f(ref.sweep)} s, {f(ref.peak)} N peak"
    return text + (f", {f(ref.offset)} N preload" if float(np.asarray(ref.offset)) != 0.0 else "")


def check_nonzero(ref: Reference, duration: float, Ts: float = 1e-3) -> None:
    """Raise :class:`ParameterError` when ``F_d`` is 0 N at every sample of ``[0, duration)``.

    A force controller asked to hold 0 N with no preload has nothing to
    track (e.g. a sinusoid with ``freq = 0``, a zero ``peak``, or a step
    after the end of the run); its metrics would be meaningless.
    """
    n = max(1, int(round(duration / Ts)))
    t = np.arange(n) * Ts
    head = min(n, 100_000)  # a long run is usually decided by its first 100 s
    for part in (t[:head], t[head:]):
        if part.size and np.any(np.asarray(evaluate(ref, jnp.asarray(part))[0]) != 0.0):
            return
    periodic = ref.kind in ("sinusoid", "chirp") and float(ref.peak) > 0.0
    if periodic and n == 1:  # the one step is t = 0, a trough of the paper's sinusoid
        field = f"duration = {duration:g} s (one control step of Ts = {Ts:g} s, at t = 0, where F_d = 0)"
        allowed = f"a duration >= {2 * Ts:g} s or offset (preload) > 0 N"
    elif periodic:
        field = f"Reference.freq = {float(ref.freq):g} Hz" + (
            f" and freq_end = {float(ref.freq_end):g} Hz" if ref.kind == "chirp" else "")
        allowed = (f"a frequency in (0, 1000] Hz that is not a multiple of the sampling rate 1/Ts = {1 / Ts:g} Hz "
                   "(sampled there, the sinusoid stays at its 0 N trough), or offset (preload) > 0 N")
    elif float(ref.peak) == 0.0:
        field, allowed = "Reference.peak = 0 N", "peak in (0, 10] N or offset (preload) > 0 N"
    else:
        field, allowed = f"Reference.t0 = {float(ref.t0):g} s", f"t0 < duration = {duration:g} s"
    raise ParameterError(f"{field} with offset (preload) = 0 N gives F_d = 0 N at every step of the "
                         f"{duration:g} s run ({ref.kind}); allowed: {allowed}")
