"""The sampled closed loop linearised as implemented: its spectral radius, per scenario, differentiable.

One implementation, used by the stability report
(:func:`jaxforce.analysis.stability.sampled_loop_radius`) and by tuning (a
barrier term and an acceptance guard, :func:`loop_radius`,
:func:`radius_barrier`).

The loop is the simulator's own one-step map
(:func:`jaxforce.simulate.control_period`: sample, control, delay, zero-order
hold, RK4 substeps) in the *linear world*: the linear part of eq. 1 plus the
Hunt-Crossley contact (eq. 2) of the given membrane, with no friction,
hysteresis, dead zone, saturation, quantisation or noise. The loop is settled
at constant reference ``F0`` and ``jax.jacfwd`` of the map at the state reached
gives the loop matrix ``J``; stable when its spectral radius is below 1. For
the learning controller the map is that of its ``u_F`` part (eq. 13, what
Property 1 concerns; the learning and adaptive laws are Theorem 1's subject).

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
"""Default settling time before the linearisation, s."""

FORCES = (0.02, 0.1, 0.2)
"""Default operating forces of the certificate, N: the paper reference's trough, middle and peak."""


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


@jax.jit(static_argnames=("controller", "n_settle"))
def loop_jacobian(controller, params, world: World, F0: Array, n_settle: int) -> tuple[Array, Array]:
    """``(J, F_eq)``: the one-step map's Jacobian after ``n_settle`` steps from rest at ``F0``, and the force reached.

    ``world`` is used as given (pass :func:`linear_world` of it for the
    certificate). Shapes: ``J`` ``(n, n)`` over the flattened carry (plant,
    amplifier, controller state, delay line); ``F_eq`` scalar, N.
    """
    step = _one_step(controller, params, world, F0)
    ps0 = plant_mod.initial_state(indentation_for_force(F0, world.membrane))
    amp0 = contact_force(ps0.x, ps0.v, world.membrane)
    carry0 = (ps0, amp0, controller.init(params), jnp.full((world.delay,), F0 / world.plant.b))
    eq = jax.lax.fori_loop(0, n_settle, lambda _, c: step(c), carry0)
    flat, unravel = ravel_pytree(eq)
    J = jax.jacfwd(lambda f: ravel_pytree(step(unravel(f)))[0])(flat)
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
    eye = jnp.eye(J.shape[-1], dtype=J.dtype)
    keep = ~jnp.all(J == eye, axis=-1) & ~jnp.all(J == eye, axis=-2)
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


def linearise(controller, params, world: World, F0, settle: float = SETTLE) -> tuple[Array, Array]:
    """``(radius, F_eq)`` of the linearised sampled loop of ``controller`` at ``F0`` N (see the module docstring).

    ``controller`` is used as given (the report and :func:`loop_radius` pass
    :func:`linear_part` of it). ``settle``: seconds simulated before the
    linearisation (static).
    """
    check_range("loop_radius", "settle", settle, 0.0, 1e4)
    w = linear_world(world)
    F0 = jnp.asarray(F0, dtype=jnp.result_type(float))
    J, F_eq = loop_jacobian(controller, params, w, F0, int(round(settle / w.Ts)))
    return spectral_radius(deflate(J)), F_eq


def loop_radius(controller, params, world: World, F0, *, settle: float = SETTLE) -> Array:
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
      settle: seconds of constant-reference simulation before the linearisation (static).

    Returns:
      Scalar radius, dimensionless (``< 1``: locally stable); ``inf`` where the settled state is not finite.
    """
    check_range("loop_radius", "F0", F0, 0.0, 10.0, lo_open=True)
    return linearise(linear_part(controller, params), params, world, F0, settle)[0]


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
