"""The sampled closed loop linearised as implemented: its spectral radius, per scenario, differentiable.

One implementation, used by the stability report
(:func:`jaxforce.analysis.stability.sampled_loop_radius`) and by tuning (a
barrier term and an acceptance guard, :func:`loop_radius`,
:func:`radius_barrier`).

The loop is the simulator's own one-step map
(:func:`jaxforce.simulate.control_period`: sample, control, delay, zero-order
hold, RK4 substeps) in the *linear world*: the linear part of eq. 1 plus the
Hunt-Crossley contact (eq. 2) of the given membrane, with no friction,
hysteresis, dead zone, saturation, quantisation or noise. ``jax.jacfwd`` of the
map at the loop's operating point for a constant reference ``F0`` gives the
loop matrix ``J``; stable when its spectral radius is below 1. For the learning
controller the map is that of its ``u_F`` part (eq. 13, what Property 1
concerns; the learning and adaptive laws are Theorem 1's subject).

The operating point. For a control law linear in its state (the ``u_F`` part,
PID+DOB: ``controller.linear``) it is the loop's equilibrium at ``F0``, solved
by Newton's method on ``carry = step(carry)``: stable and unstable loops alike,
to rounding, and about 5-20x cheaper than simulating towards it. Its
derivative follows the implicit function theorem. A nonlinear law (MFITSMC) is
simulated for 3 s instead and linearised at the state reached. Either way, a
loop whose linearisation point is not within 1 % of ``F0`` is refused (its
radius is raised to at least ``1 + |F_eq / F0 - 1|``): before this rule, a
loop that lost contact while settling was linearised off the tissue, where the
free plant's radius (<= 1) certified it.

Spectral radius: ``max |eig(J)|`` with ``jnp.linalg.eigvals``, whose
derivative (JAX's ``eig`` JVP rule, ``d lambda_i = (V^-1 dJ V)_ii``) is
available on CPU in the JAX this package runs with (0.10) and is checked
against central differences in the tests. It is exact where the dominant
eigenvalue is simple (a complex pair counts once: both have the same
modulus and derivative). States the map leaves exactly unchanged
(constants such as a Bouc-Wen state with zero parameters) would add
eigenvalues 1, and so would states that change but feed nothing back (an
error integral a controller carries unused): their rows and columns are
zeroed (:func:`deflate`), which leaves the other eigenvalues unchanged (the
matrix is block-triangular in them) and keeps every eigenvalue semisimple,
so the derivative stays defined.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array
from jax.flatten_util import ravel_pytree

from .._pytree import strong_floats
from ..controllers.base import RefSample
from ..controllers.compose import LearningParams, compose
from ..controllers.feedback import Feedback
from ..simulate import control_period
from ..validation import check_range
from ..world import plant as plant_mod
from ..world.contact import contact_force, indentation_for_force
from ..world.drive import Drive
from ..world.plant import BoucWen, Friction
from ..world.presets import World
from ..world.sensors import Sensors

SETTLE = 3.0
"""Settling time before the linearisation of a nonlinear control law, s."""

START_UP = 0.002
"""Start-up simulated before the Newton solve of a linear control law, s: two samples, after which
the derivative filters hold a previous sample (their one-off start-up state is constant)."""

NEWTON_STEPS = 8
"""Newton steps on the equilibrium of a linear control law's loop (the contact is the only nonlinearity
left in the linear world; the iteration converges quadratically from the contact equilibrium)."""

PIN_STEPS = 2
"""Newton steps over the controller, amplifier and delay-line states alone, with the tool held at rest
at ``F0``'s indentation, before the :data:`NEWTON_STEPS` over every in-loop state. With the contact
(the one nonlinearity) fixed the rest of the map is linear, so one step solves it. A law with integral
action then sits at its equilibrium, and the full steps only polish it. Without this start, the
first full step from the start-up state could throw the tool off the tissue on soft membranes
(``nu`` > 1: the contact stiffness is small at small indentation), where the contact force has no
derivative and Newton stalls (PID+DOB's box set on 5 of 384 box membranes; where checked, their 3 s
simulation settles at ``F0``)."""

SETTLED_TOL = 1e-2
"""Relative force error within which the linearisation point counts as the operating point."""

FORCES = (0.02, 0.1, 0.2)
"""Default operating forces of the certificate, N: the paper reference's trough, middle and peak."""

F0_MAX = 10.0
"""Largest operating force of a linearisation, N: a force ``F0`` is in ``(0, F0_MAX]`` (the Hunt-Crossley
stiffness vanishes at 0 N, so there is no loop to linearise there)."""


def check_force(where: str, name: str, F0) -> None:
    """Raise :class:`jaxforce.ParameterError` unless the operating force ``F0`` is in ``(0, F0_MAX]`` N."""
    check_range(where, name, F0, 0.0, F0_MAX, lo_open=True)


def linear_world(world: World) -> World:
    """The world reduced to the linear part of eq. 1 plus contact: no friction,
    hysteresis, dead zone, saturation, quantisation or noise; same timing, delay and membrane."""
    p = world.plant
    lin = p.replace(
        drive=Drive(u_max=1e9, u_dz=0.0, dac_step=0.0),
        friction=Friction(F_c=0.0, F_s=0.0),
        hysteresis=BoucWen(A=0.0, beta=0.0, gamma=0.0, k_h=0.0),  # z_bw constant: deflated below
    )
    return world.replace(plant=lin, sensors=Sensors(force_noise=0.0, encoder_res=0.0))


def linear_part(controller, params):
    """The controller whose loop is linearised: the ``u_F`` part (eq. 13) for the learning
    controller (parameters :class:`~jaxforce.controllers.compose.LearningParams`), else ``controller``."""
    if isinstance(params, LearningParams):
        return compose(Feedback(), name="feedback")
    return controller


def _one_step(controller, params, world: World, F0):
    """The sampled loop's one-step map ``carry -> carry`` at constant reference ``F0``, noise-free."""
    ref = RefSample(F0, jnp.zeros_like(F0))

    def step(carry):
        ps, amp, cs, queue = carry
        per = control_period(controller, params, world, world.membrane, ps, amp, cs, queue, ref, jnp.zeros_like(F0))
        return per.plant_state, per.amp, per.ctrl_state, per.queue

    return step


def in_loop(J: Array) -> Array:
    """Mask ``(n,)`` of the states inside the loop: not constant (identity row) and read by another
    state (not an identity column); see :func:`deflate`."""
    eye = jnp.eye(J.shape[-1], dtype=J.dtype)
    return ~jnp.all(J == eye, axis=-1) & ~jnp.all(J == eye, axis=-2)


def _newton_step(f, x: Array, J: Array, fixed: Array | None = None) -> Array:
    """One Newton step on the fixed point ``f(x) = x`` over the in-loop states (the others kept):
    ``x + (I - J)^-1 (f(x) - x)`` with ``J`` the Jacobian of ``f`` at ``x``. ``fixed``: a mask of
    states held where they are as well (their equations dropped)."""
    keep = in_loop(J) if fixed is None else in_loop(J) & ~fixed
    eye = jnp.eye(J.shape[-1], dtype=J.dtype)
    both = keep[:, None] & keep[None, :]
    M = jnp.where(both, eye - J, eye)
    r = jnp.where(keep, f(x) - x, 0.0)
    return x + jnp.linalg.lstsq(M, r)[0]


@jax.jit(static_argnames=("controller", "n_settle", "newton"))
def loop_jacobian(controller, params, world: World, F0: Array, n_settle: int, newton: int = 0
                  ) -> tuple[Array, Array]:
    """``(J, F_eq)``: the one-step map's Jacobian at its operating point for reference ``F0``, and the force there.

    From rest at the contact equilibrium of ``F0``, ``n_settle`` steps are simulated; then, with the
    tool put back at rest there, :data:`PIN_STEPS` Newton steps over the other in-loop states and
    ``newton`` over all of them (:func:`in_loop`) solve the fixed point ``carry = step(carry)``,
    which reaches the equilibrium of a stable and of an unstable loop alike.
    Derivatives of the fixed point follow the implicit function theorem: the Newton iterates are
    held constant and one last step at the solution, with its matrix held constant too, carries
    ``(I - J)^-1 df/dparams``. ``newton = 0`` linearises at the state the settle reached.

    ``world`` is used as given (pass :func:`linear_world` of it for the
    certificate). Shapes: ``J`` ``(n, n)`` over the flattened carry (plant,
    amplifier, controller state, delay line); ``F_eq`` scalar, N.
    """
    step = _one_step(controller, params, world, F0)
    ps0 = plant_mod.initial_state(indentation_for_force(F0, world.membrane))
    amp0 = contact_force(ps0.x, ps0.v, world.membrane)
    carry0 = (ps0, amp0, controller.init(params), jnp.full((world.delay,), F0 / world.plant.b))
    eq = jax.lax.fori_loop(0, n_settle, lambda _, c: step(c), carry0)
    if newton:  # the tool back at rest at F0's indentation (the start-up moved it), see PIN_STEPS
        eq = (ps0, *eq[1:])
    flat, unravel = ravel_pytree(eq)
    f = lambda v: ravel_pytree(step(unravel(v)))[0]
    if newton:
        const = jax.lax.stop_gradient
        step_c = _one_step(controller, jax.tree_util.tree_map(const, params), jax.tree_util.tree_map(const, world), const(F0))
        f_c = lambda v: ravel_pytree(step_c(unravel(v)))[0]
        zeros = jax.tree_util.tree_map(jnp.zeros_like, eq)  # the mask of the tool's position and velocity:
        pinned = ravel_pytree((zeros[0]._replace(x=jnp.ones_like(ps0.x), v=jnp.ones_like(ps0.v)), *zeros[1:]))[0] > 0
        x = jax.lax.fori_loop(0, PIN_STEPS, lambda _, v: _newton_step(f_c, v, jax.jacfwd(f_c)(v), pinned), const(flat))
        x = jax.lax.fori_loop(0, newton, lambda _, v: _newton_step(f_c, v, jax.jacfwd(f_c)(v)), x)
        x = jax.lax.stop_gradient(x)
        flat = _newton_step(f, x, jax.lax.stop_gradient(jax.jacfwd(f)(x)))
        eq = unravel(flat)
    J = jax.jacfwd(f)(flat)
    return J, contact_force(eq[0].x, eq[0].v, world.membrane)


def deflate(J: Array) -> Array:
    """``J`` with the rows and columns of states outside the loop zeroed.

    Two kinds of state sit outside the feedback loop and each adds an
    eigenvalue 1 that says nothing about its stability: a *constant* state
    (its row is exactly the identity row: nothing changes it) and an *unread*
    state (its column is exactly the identity column: it changes, but no other
    state depends on it, e.g. an error integral a controller carries and never
    uses). Either way ``J`` is block-triangular in that state, so zeroing its
    row and column removes that eigenvalue 1 and leaves the others unchanged.
    """
    keep = in_loop(J)
    return jnp.where(keep[..., :, None] & keep[..., None, :], J, 0.0)


def spectral_radius(J: Array) -> Array:
    """``max |eig(J)|`` of a deflated loop matrix; ``inf`` if ``J`` is not finite (gradient-safe)."""
    finite = jnp.all(jnp.isfinite(J))
    Js = jnp.where(finite, J, 0.0)  # double where: no NaN reaches eig or its derivative
    rho = _dominant_modulus(Js) if J.shape[-1] else jnp.zeros((), J.dtype)
    return jnp.where(finite, rho, jnp.inf)


@jax.custom_jvp
def _dominant_modulus(J: Array) -> Array:
    """``max |eig(J)|`` whose derivative uses the dominant eigenpair only.

    The derivative of all eigenvalues (JAX's ``eig`` rule) needs every eigenvector; a loop
    matrix has repeated (zeroed, delay-line) eigenvalues whose eigenvectors are degenerate, and
    their NaNs would reach the radius' derivative through the ``max``. Only the dominant one
    matters: ``d lambda = u^T dJ v / (u^T v)`` with ``v``, ``u`` its right and left eigenvectors,
    and ``d|lambda| = Re(conj(lambda) d lambda) / |lambda|`` (exact where it is simple; a complex
    pair has one modulus and one derivative).
    """
    return jnp.max(jnp.abs(jnp.linalg.eigvals(J)))


@_dominant_modulus.defjvp
def _dominant_modulus_jvp(primals, tangents):
    (J,), (dJ,) = primals, tangents
    w, V = jnp.linalg.eig(J)
    i = jnp.argmax(jnp.abs(w))
    lam, v = w[i], V[:, i]
    wl, U = jnp.linalg.eig(J.T)
    u = U[:, jnp.argmin(jnp.abs(wl - lam))]
    dJc = dJ.astype(v.dtype)
    den = u @ v
    dlam = (u @ dJc @ v) / jnp.where(den == 0, 1.0, den)
    r = jnp.abs(lam)
    dr = jnp.where(r > 0, jnp.real(jnp.conj(lam) * dlam) / jnp.where(r > 0, r, 1.0), 0.0)
    return r.astype(J.dtype), dr.astype(J.dtype)


def is_linear(controller) -> bool:
    """Does the controller declare its control law linear in its state (attribute ``linear``)?

    Then its loop Jacobian depends on the operating point only through the plant, and the
    certificate solves for the equilibrium (Newton) instead of simulating towards it."""
    return bool(getattr(controller, "linear", False))


def settled(F_eq: Array, F0: Array, tol: float = SETTLED_TOL) -> Array:
    """Did the loop reach ``F0`` at the linearisation point: ``|F_eq - F0| <= tol F0`` (finite)?"""
    return jnp.isfinite(F_eq) & (jnp.abs(F_eq - F0) <= tol * F0)


def linearise(controller, params, world: World, F0, settle: float | None = None) -> tuple[Array, Array]:
    """``(radius, F_eq)`` of the linearised sampled loop of ``controller`` at ``F0`` N (see the module docstring).

    ``controller`` is used as given (the report and :func:`loop_radius` pass
    :func:`linear_part` of it). The operating point (``settle = None``): for a
    linear control law (:func:`is_linear`), the loop's equilibrium at ``F0``
    solved by Newton's method after :data:`START_UP` s; otherwise the state reached
    after :data:`SETTLE` s of simulation. A number ``settle`` simulates that
    long and linearises there (no Newton solve).

    Where the operating point is not within 1 % of ``F0`` (:func:`settled`: the
    loop lost contact, drifted or diverged on the way), the radius returned is
    at least ``1 + |F_eq / F0 - 1|``: a loop is never certified at a state other
    than its operating point (a contact-free state would show the free plant's
    radius, <= 1), and the penalty shrinks as the loop comes closer to settling.
    """
    w = linear_world(world)
    F0 = jnp.asarray(F0, dtype=jnp.result_type(float))
    if settle is None:
        newton = NEWTON_STEPS if is_linear(controller) else 0
        settle = START_UP if newton else SETTLE
    else:
        check_range("loop_radius", "settle", settle, 0.0, 1e4)
        newton = 0
    J, F_eq = loop_jacobian(controller, strong_floats(params), w, F0, int(round(settle / w.Ts)), newton)
    rho = spectral_radius(deflate(J))
    off = jnp.where(jnp.isfinite(F_eq), jnp.abs(F_eq / F0 - 1.0), jnp.inf)
    return jnp.where(settled(F_eq, F0), rho, jnp.maximum(rho, 1.0 + off)), F_eq


def loop_radius(controller, params, world: World, F0, *, settle: float | None = None) -> Array:
    """Spectral radius of the linearised sampled closed loop as implemented, at constant force ``F0``.

    The certificate of one scenario: any membrane, plant timing and delay in
    ``world``; differentiable in ``params`` and in the world's data fields
    (``jax.grad``), and ``jax.vmap``-able over worlds (one per scenario or
    membrane) and operating forces. Equals the report's
    ``StabilityReport.loop_radius[F0]`` for the same arguments.

    Args:
      controller: controller object (its ``u_F`` part is linearised for the learning controller).
      params: its parameter pytree.
      world: the scenario's world (its nonlinearities are dropped: :func:`linear_world`).
      F0: operating force, N (> 0: the Hunt-Crossley stiffness vanishes at 0 N).
      settle: ``None`` (default) for the operating point of :func:`linearise`; seconds of
        constant-reference simulation to linearise after instead (static).

    Returns:
      Scalar radius, dimensionless (``< 1``: locally stable); ``inf`` where the operating point is
      not finite; at least ``1 + |F_eq / F0 - 1|`` where the loop did not reach ``F0`` (:func:`linearise`).
    """
    check_force("loop_radius", "F0", F0)
    return linearise(linear_part(controller, params), params, world, F0, settle)[0]


def loop_radii(controller, params, worlds: World, forces) -> Array:
    """:func:`loop_radius` on each of ``worlds`` at each of ``forces``: the certificate of a batch.

    Args:
      controller: controller object.
      params: its parameter pytree (one set for every world).
      worlds: a :class:`~jaxforce.World` whose leaves carry a leading axis of ``N`` worlds (one per
        scenario or membrane, e.g. built with ``jax.vmap``).
      forces: operating forces, N, shape ``(K,)``, each in ``(0, 10]``.

    Returns:
      Radii, dimensionless, shape ``(N, K)``; differentiable in ``params`` like :func:`loop_radius`.
    """
    check_force("loop_radii", "forces", forces)
    one = lambda w: jax.vmap(lambda F0: loop_radius(controller, params, w, F0))(forces)
    return jax.vmap(one)(worlds)


def radius_barrier(radius: Array, radius_max: float = 1.0, width: float = 0.02) -> Array:
    """Smooth barrier ``softplus((radius - radius_max) / width)`` for the tuning objective.

    About ``exp(-5) = 0.007`` at ``radius_max - 5 width``, ``log 2`` at
    ``radius_max``, and growing like ``(radius - radius_max) / width`` beyond;
    smooth and monotone, so its gradient pushes the radius down before the
    margin is crossed. ``inf`` for an infinite radius.

    Args:
      radius: spectral radius (any shape), e.g. from :func:`loop_radius`.
      radius_max: the margin, dimensionless (> 0).
      width: softness, dimensionless (> 0).
    """
    check_range("radius_barrier", "radius_max", radius_max, 0.0, 1e6, lo_open=True)
    check_range("radius_barrier", "width", width, 0.0, 1e6, lo_open=True)
    return jax.nn.softplus((radius - radius_max) / width)
