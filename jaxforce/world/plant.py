"""USM-driven tool: plant dynamics (paper eq. 1) and its fixed-step integrator.

    m x'' + c x' + k x + f_n(x, x') = b q(u) - F(x, x')

``f_n = f_fric + f_hyst``: Stribeck + Coulomb friction with a smooth sign (or
LuGre with a bristle state) and Bouc-Wen hysteresis. ``F`` is the
Hunt-Crossley contact force (:mod:`jaxforce.world.contact`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from .._pytree import pytree, static_field
from .contact import Membrane, contact_force
from .drive import Drive
from ..validation import ParameterError, check_choice, check_range

FRICTION_MODELS = ("stribeck", "lugre")


@pytree
class Friction:
    """Friction parameters.

    ``stribeck``: ``f = (F_c + (F_s - F_c) exp(-(v/v_s)^2)) tanh(v/v_eps)``.
    ``lugre``: bristle state ``z' = v - sigma0 |v| z / g(v)``,
    ``f = sigma0 z + sigma1 z' + sigma2 v``, ``g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2)``.

    Attributes:
      F_c: Coulomb level, N.
      F_s: static (stiction) level, N.
      v_s: Stribeck velocity, m/s.
      v_eps: smooth-sign velocity, m/s (stribeck only).
      sigma0: bristle stiffness, N/m (lugre only).
      sigma1: bristle damping, N s/m (lugre only).
      sigma2: viscous term, N s/m (lugre only; the plant's c is separate).
      model: ``"stribeck"`` or ``"lugre"`` (structure).
    """

    F_c: Array = 0.05  # N
    F_s: Array = 0.08  # N
    v_s: Array = 1e-3  # m/s
    v_eps: Array = 1e-4  # m/s
    sigma0: Array = 1e5  # N/m
    sigma1: Array = 30.0  # N s/m
    sigma2: Array = 0.0  # N s/m
    model: str = static_field("stribeck")

    def __post_init__(self):
        check_choice("Friction", "model", self.model, FRICTION_MODELS)
        check_range("Friction", "F_c", self.F_c, 0.0)
        check_range("Friction", "F_s", self.F_s, 0.0)
        check_range("Friction", "v_s", self.v_s, 0.0, lo_open=True)
        check_range("Friction", "v_eps", self.v_eps, 0.0, lo_open=True)
        check_range("Friction", "sigma0", self.sigma0, 0.0, lo_open=True)
        check_range("Friction", "sigma1", self.sigma1, 0.0)
        check_range("Friction", "sigma2", self.sigma2, 0.0)


@pytree
class BoucWen:
    """Bouc-Wen hysteresis ``z' = A x' - beta |x'| z - gamma x' |z|``, ``f_hyst = k_h z``.

    Attributes:
      A: dimensionless.
      beta: 1/m.
      gamma: 1/m.
      k_h: N/m (``|f_hyst| <= k_h A / (beta + gamma)``).
    """

    A: Array = 1.0
    beta: Array = 5e4  # 1/m
    gamma: Array = 5e4  # 1/m
    k_h: Array = 5e3  # N/m

    def __post_init__(self):
        check_range("BoucWen", "A", self.A, 0.0)
        check_range("BoucWen", "beta", self.beta, 0.0)
        check_range("BoucWen", "gamma", self.gamma, 0.0)
        check_range("BoucWen", "k_h", self.k_h, 0.0)


@pytree
class Plant:
    """Plant parameters (paper eq. 1; spec section 1).

    Attributes:
      m: effective moving mass, kg.
      c: viscous damping, N s/m.
      k: stiffness (preload spring), N/m.
      b: electromechanical ratio, N/V.
      drive: saturation, dead zone, DAC.
      friction: friction law.
      hysteresis: Bouc-Wen hysteresis.
      travel: ``(x_min, x_max)``, m: the stage's travel around the membrane
        surface (``x = 0``), +-10 mm by default (structure). A start ``x0``
        outside it is refused before anything compiles
        (:func:`jaxforce.world.presets.check_start`).
    """

    m: Array = 0.1  # kg
    c: Array = 20.0  # N s/m
    k: Array = 0.0  # N/m
    b: Array = 0.2  # N/V
    drive: Drive = Drive()
    friction: Friction = Friction()
    hysteresis: BoucWen = BoucWen()
    travel: tuple[float, float] = static_field((-10e-3, 10e-3))  # m

    def __post_init__(self):
        lo, hi = _pair("Plant", "travel", self.travel)
        check_range("Plant", "travel[0]", lo, -1.0, 0.0)
        check_range("Plant", "travel[1]", hi, 0.0, 1.0, lo_open=True)
        check_range("Plant", "m", self.m, 0.0, lo_open=True)
        check_range("Plant", "c", self.c, 0.0)
        check_range("Plant", "k", self.k, 0.0)
        check_range("Plant", "b", self.b, 0.0, lo_open=True)


def _pair(where: str, name: str, value) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(f"{where}.{name} = {value!r} must be a pair (x_min, x_max) of numbers, m") from None
    return lo, hi


class PlantState(NamedTuple):
    """Plant state (scalars, or batched arrays under ``vmap``).

    Attributes:
      x: tool position, m (> 0 is indentation).
      v: velocity, m/s.
      z_bw: Bouc-Wen state, m.
      z_lg: LuGre bristle deflection, m (0 with Stribeck friction).
    """

    x: Array
    v: Array
    z_bw: Array
    z_lg: Array


def initial_state(x0: Array = 0.0, v0: Array = 0.0) -> PlantState:
    """Rest state at ``x0`` m (0: touching the membrane; < 0: out of contact)."""
    x0 = jnp.asarray(x0)
    x0 = x0.astype(jnp.result_type(x0, 0.0))  # floating, keeping float32 inputs float32
    z = jnp.zeros_like(x0)
    return PlantState(x0, z + v0, z, z)


def _stribeck_level(v: Array, f: Friction) -> Array:
    return f.F_c + (f.F_s - f.F_c) * jnp.exp(-jnp.square(v / f.v_s))


def friction_force(v: Array, z_lg: Array, f: Friction) -> Array:
    """Friction force, N, opposing motion."""
    g = _stribeck_level(v, f)
    if f.model == "stribeck":
        return g * jnp.tanh(v / f.v_eps)
    dz = v - f.sigma0 * jnp.abs(v) * z_lg / g
    return f.sigma0 * z_lg + f.sigma1 * dz + f.sigma2 * v


def nonlinear_force(s: PlantState, p: Plant) -> Array:
    """``f_n = f_fric + f_hyst``, N (paper eq. 1)."""
    return friction_force(s.v, s.z_lg, p.friction) + p.hysteresis.k_h * s.z_bw


def acceleration(s: PlantState, u_drive: Array, p: Plant, mem: Membrane, F: Array | None = None) -> Array:
    """``x''``, m/s^2, from eq. 1 with the drive output ``u_drive`` (V, after ``q``).

    ``F``: the contact force at ``s`` if the caller already has it (N); computed otherwise.
    """
    F = contact_force(s.x, s.v, mem) if F is None else F
    return (p.b * u_drive - F - p.c * s.v - p.k * s.x - nonlinear_force(s, p)) / p.m


def derivative(s: PlantState, u_drive: Array, p: Plant, mem: Membrane, F: Array | None = None) -> PlantState:
    """Time derivative of the state; the LuGre bristle state is integrated separately.

    ``F``: the contact force at ``s`` if known (see :func:`acceleration`).
    """
    bw = p.hysteresis
    dz_bw = bw.A * s.v - bw.beta * jnp.abs(s.v) * s.z_bw - bw.gamma * s.v * jnp.abs(s.z_bw)
    a = acceleration(s, u_drive, p, mem, F)
    return PlantState(s.v, a, dz_bw, jnp.zeros_like(s.z_lg))


def rk4(f, y, h, k1=None):
    """One classical Runge-Kutta step of ``y' = f(y)`` over pytrees (``k1 = f(y)`` if given)."""
    tm = jax.tree_util.tree_map
    k1 = f(y) if k1 is None else k1
    k2 = f(tm(lambda a, b: a + 0.5 * h * b, y, k1))
    k3 = f(tm(lambda a, b: a + 0.5 * h * b, y, k2))
    k4 = f(tm(lambda a, b: a + h * b, y, k3))
    return tm(lambda a, b1, b2, b3, b4: a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4), y, k1, k2, k3, k4)


def _lugre_update(z: Array, v: Array, h: Array, f: Friction) -> Array:
    """Exact step of ``z' = v - a z`` with ``a = sigma0 |v| / g(v)`` frozen over ``h``.

    Unconditionally stable for any bristle stiffness (an operator splitting: exact in ``z`` with
    ``a`` frozen, after the RK4 substep; docs/model.md, "LuGre integration").
    """
    g = _stribeck_level(v, f)
    decay = jnp.exp(-f.sigma0 * jnp.abs(v) * h / g)
    z_ss = g * jnp.sign(v) / f.sigma0
    return z * decay + z_ss * (1.0 - decay)


def step(s: PlantState, u_drive: Array, h: Array, p: Plant, mem: Membrane, F0: Array | None = None) -> PlantState:
    """Advance the plant by ``h`` seconds with the drive output held (zero-order hold).

    RK4 on ``(x, v, z_bw)``; with LuGre friction the bristle state is frozen
    during the RK4 stages and then advanced exactly with the mean velocity.

    ``F0``: the contact force at ``s`` (N), if the caller has it: the first
    RK4 stage then uses it instead of evaluating eq. 2 again. The simulation
    loop evaluates the force at the end of every substep anyway (for the
    sensor's amplifier), which is the next substep's first stage: passing it
    on saves one of five Hunt-Crossley evaluations per substep (the general
    power ``x**nu`` is the costliest operation of a swept-``nu`` sweep).

    The three integrated components travel through the stages as one stacked
    array of shape ``(3,)`` (``(N, 3)`` under ``vmap``), not as three arrays.
    Same arithmetic, results equal to an ulp or so, but XLA:CPU has no
    multi-output fusion: with three separate outputs per stage it fuses each
    output on its own and recomputes the cheap part of every earlier stage
    inside each later kernel (~860 elementwise operations per substep instead
    of ~430). Stacked, every stage is one kernel that writes its derivative
    once. Measured (same-process A/B, ``python -m experiments.bench.ablate``):
    1.2-1.3x faster batched runs, 1.7x on the substep alone.
    """
    z_lg = s.z_lg

    def f(y, F=None):
        d = derivative(PlantState(y[0], y[1], y[2], z_lg), u_drive, p, mem, F)
        return jnp.stack([d.x, d.v, d.z_bw])

    y0 = jnp.stack([s.x, s.v, s.z_bw])
    y = rk4(f, y0, h, None if F0 is None else f(y0, F0))
    new = PlantState(y[0], y[1], y[2], z_lg)
    if p.friction.model == "lugre":
        z = _lugre_update(s.z_lg, 0.5 * (s.v + new.v), h, p.friction)
        new = new._replace(z_lg=z)
    return new


def energy(s: PlantState, p: Plant) -> Array:
    """Stored energy of the free plant, J: ``m v^2/2 + k x^2/2 + k_h z_bw^2 / (2 A)``.

    The last term is the Bouc-Wen element's storage function; with
    ``beta >= |gamma|`` its dissipation is non-negative, so without input and
    contact this energy never increases with Stribeck friction. It leaves out
    LuGre's bristle energy ``sigma0 z^2 / 2``, so with LuGre it can rise slightly.
    """
    bw = p.hysteresis
    a = jnp.where(bw.A > 0, bw.A, 1.0)
    return 0.5 * p.m * s.v**2 + 0.5 * p.k * s.x**2 + jnp.where(bw.A > 0, 0.5 * bw.k_h * s.z_bw**2 / a, 0.0)
