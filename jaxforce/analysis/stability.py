"""Stability checks of the paper's conditions, as a report object.

* **Property 1 (Hurwitz)**: ``s^2 + k_mu s + k_beta`` with ``k_mu = (1 + mu)/alpha``,
  ``k_beta = beta/alpha``, and the eigenvalues of ``A`` (eq. 23).
* **Discrete time**: the error model (23) as the controller discretises it
  (forward Euler at ``Ts``: ``e_{k+1} = (I + Ts A) e_k``), and the *sampled
  closed loop* as actually implemented: plant (linear part of eq. 1 plus the
  Hunt-Crossley contact), zero-order hold, RK4 substeps, computational delay,
  and the controller's own filters and integrator. The loop is linearised by
  ``jax.jacfwd`` of its one-step map at equilibria with constant force
  ``F0``; stable when the spectral radius is below 1. For the learning
  controller this is done for the ``u_F`` part (what Property 1 concerns);
  the learning and adaptive laws are the subject of Theorem 1.
* **Lyapunov**: ``P`` solving ``A^T P + P A = -Q`` (residual, symmetry,
  positive definiteness) and ``lambda_min(Q)``.
* **Theorem 1 along a trajectory**: because the simulator knows the true
  plant it computes the ideal ``u_n*`` of eq. 12 at every step; the residual
  ``eps = u_n* - u_NN`` feeds the error dynamics (eq. 23). Reported: the
  fraction of steps where ``rho_hat >= |eps|`` (a conservative check of
  ``rho_hat >= Delta_u``), the fraction of those after which
  ``V_e = e^T P e / 2`` decreased, and the trend of ``||e||``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..world import plant as plant_mod
from ..world.contact import contact_force, indentation_for_force
from ..controllers.base import RefSample
from ..controllers.feedback import FeedbackGains, error_model
from ..controllers.compose import LearningParams, compose
from ..controllers.feedback import Feedback, check_hurwitz, hurwitz
from ..world.drive import Drive
from ..controllers.lyapunov import solve_lyapunov
from .metrics import from_accumulators
from ..simulate import control_period
from ..world.plant import BoucWen, Friction
from ..world.sensors import Sensors
from ..validation import ParameterError
from ..world.presets import World


def _linear_world(world: World) -> World:
    """The world reduced to the linear part of eq. 1 plus contact: no friction,
    hysteresis, dead zone, saturation, quantisation or noise; same timing and delay."""
    p = world.plant
    lin = p.replace(
        drive=Drive(u_max=1e9, u_dz=0.0, dac_step=0.0),
        friction=Friction(F_c=0.0, F_s=0.0),
        hysteresis=BoucWen(A=0.0, beta=0.0, gamma=0.0, k_h=0.0),  # z_bw constant: dropped below
    )
    return world.replace(plant=lin, sensors=Sensors(force_noise=0.0, encoder_res=0.0))


def _one_step(controller, params, world: World, F0):
    """The sampled closed loop's one-step map ``carry -> carry`` at constant reference ``F0``
    (the simulator's own :func:`~jaxforce.simulate.control_period`, noise-free)."""
    ref = RefSample(F0, jnp.zeros_like(F0))

    def step(carry):
        ps, amp, cs, queue = carry
        per = control_period(controller, params, world, world.membrane, ps, amp, cs, queue, ref, jnp.zeros_like(F0))
        return per.plant_state, per.amp, per.ctrl_state, per.queue

    return step


@jax.jit(static_argnames=("controller", "n_settle"))
def _loop_jacobian(controller, params, world: World, F0, n_settle: int):
    step = _one_step(controller, params, world, F0)
    ps0 = plant_mod.initial_state(indentation_for_force(F0, world.membrane))
    amp0 = contact_force(ps0.x, ps0.v, world.membrane)
    carry0 = (ps0, amp0, controller.init(params), jnp.full((world.delay,), F0 / world.plant.b))
    eq = jax.lax.fori_loop(0, n_settle, lambda _, c: step(c), carry0)
    flat, unravel = ravel_pytree(eq)
    J = jax.jacfwd(lambda f: ravel_pytree(step(unravel(f)))[0])(flat)
    return J, contact_force(eq[0].x, eq[0].v, world.membrane)


def sampled_loop_radius(controller, params, world: World, F0: float, settle: float = 3.0) -> tuple[float, bool]:
    """Spectral radius of the linearised sampled closed loop at constant force ``F0`` N.

    The equilibrium is approached by simulating the linear world with
    constant reference for ``settle`` seconds; ``jax.jacfwd`` of the one-step
    map at the state reached gives the loop matrix. States that the map
    leaves unchanged (constants such as ``P``) are removed before taking
    eigenvalues.

    Returns:
      ``(radius, settled)``: ``settled`` is False when the force had not come
      within 1 % of ``F0`` (a slow or unstable loop; the radius is then the
      one at the state reached). A non-finite Jacobian gives ``inf``.
    """
    w = _linear_world(world)
    F0 = jnp.asarray(F0, dtype=jnp.result_type(float))
    J, F_eq = _loop_jacobian(controller, params, w, F0, int(round(settle / w.Ts)))
    J = np.asarray(J, dtype=float)
    if not np.all(np.isfinite(J)):
        return float("inf"), False
    settled = bool(np.isfinite(float(F_eq)) and abs(float(F_eq) - float(F0)) <= 1e-2 * float(F0))
    eye = np.eye(J.shape[0])
    dyn = ~np.all(J == eye, axis=1)  # rows that are exact identity rows are constants
    Jd = J[np.ix_(dyn, dyn)]
    return (float(np.max(np.abs(np.linalg.eigvals(Jd)))) if Jd.size else 0.0), settled


@dataclasses.dataclass
class StabilityReport:
    """Result of :func:`stability_report`. ``ok`` is the conjunction of the static checks.

    Attributes:
      controller: controller name.
      hurwitz: Property 1 holds (None if the controller has no ``u_F`` gains).
      k_mu, k_beta: coefficients of the characteristic polynomial.
      eig_A: eigenvalues of ``A`` (eq. 23), as ``[re, im]`` pairs.
      euler_radius: spectral radius of ``I + Ts A`` (error model as discretised).
      loop_radius: ``{F0: spectral radius}`` of the linearised sampled closed loop.
      P: Lyapunov solution; ``lyap_residual``: ``||A^T P + P A + Q||``;
      P_symmetric, P_posdef, P_eig, lambda_min_Q: its properties.
      theorem1: dict of the trajectory checks (None without a simulation result).
      notes: human-readable remarks.
    """

    controller: str
    hurwitz: bool | None = None
    k_mu: float | None = None
    k_beta: float | None = None
    eig_A: list | None = None
    euler_radius: float | None = None
    loop_radius: dict = dataclasses.field(default_factory=dict)
    P: list | None = None
    lyap_residual: float | None = None
    lyap_tol: float = 1e-9
    P_symmetric: bool | None = None
    P_posdef: bool | None = None
    P_eig: list | None = None
    lambda_min_Q: float | None = None
    theorem1: dict | None = None
    notes: list = dataclasses.field(default_factory=list)

    @property
    def discrete_stable(self) -> bool:
        radii = list(self.loop_radius.values())
        ok = all(r < 1.0 for r in radii)
        if self.euler_radius is not None:
            ok = ok and self.euler_radius < 1.0
        return ok

    @property
    def ok(self) -> bool:
        checks = [self.discrete_stable]
        if self.hurwitz is not None:
            checks += [self.hurwitz, bool(self.P_posdef), bool(self.P_symmetric), (self.lyap_residual or 0) <= self.lyap_tol]
        return all(checks)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["loop_radius"] = {f"{k:g}": v for k, v in self.loop_radius.items()}
        d["discrete_stable"] = self.discrete_stable
        d["ok"] = self.ok
        return d

    def table(self) -> str:
        """A plain-text summary for the CLI."""
        yes = lambda b: "n/a" if b is None else ("yes" if b else "NO")
        rows = [f"stability report: {self.controller}  ->  {'OK' if self.ok else 'NOT OK'}"]
        if self.hurwitz is not None:
            rows.append(f"  Property 1 Hurwitz (s^2 + {self.k_mu:.4g} s + {self.k_beta:.4g}): {yes(self.hurwitz)}")
            eig = ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in self.eig_A)
            rows.append(f"  eig(A): {eig}")
            rows.append(f"  error model, Euler at Ts: spectral radius {self.euler_radius:.6f}")
            rows.append(
                f"  Lyapunov P: residual {self.lyap_residual:.2e}, symmetric {yes(self.P_symmetric)}, "
                f"P > 0 {yes(self.P_posdef)} (eig {', '.join(f'{v:.4g}' for v in self.P_eig)}), "
                f"lambda_min(Q) = {self.lambda_min_Q:.4g}"
            )
        for F0, r in self.loop_radius.items():
            rows.append(f"  sampled closed loop at F0 = {F0:g} N: spectral radius {r:.6f} ({'stable' if r < 1 else 'UNSTABLE'})")
        if self.theorem1:
            t = self.theorem1
            rows.append(
                f"  Theorem 1 along the run: rho_hat >= |eps| on {100 * t['condition_fraction']:.1f} % of steps; "
                f"V_e decreased after {100 * t['v_decrease_fraction']:.1f} % of those; "
                f"||e|| trend {t['e_trend']:+.3g} /s"
            )
            if "eps_abs_p95" in t:
                rows.append(
                    f"    |eps| median {t['eps_abs_median']:.4g} V, 95th pct {t['eps_abs_p95']:.4g} V; "
                    f"final rho_hat {t['rho_hat_final']:.4g} V"
                )
        rows += [f"  note: {n}" for n in self.notes]
        return "\n".join(rows)


def lyapunov_check(gains: FeedbackGains, b_hat: float, q) -> dict:
    """``P`` for the error model and its properties.

    ``P`` is the controller's own (JAX, the run's dtype); the residual is
    evaluated in float64 numpy and compared with a dtype-aware tolerance
    (``residual_tol``: 1e-9 in float64, 1e-4 in float32).
    """
    A, B = error_model(gains, jnp.asarray(b_hat, dtype=jnp.result_type(float)))
    Q = jnp.diag(jnp.asarray(q, dtype=A.dtype))
    P = solve_lyapunov(A, Q)
    tol = 1e-9 if P.dtype == jnp.float64 else 1e-4
    A, P, Q = (np.asarray(v, dtype=float) for v in (A, P, Q))
    res = A.T @ P + P @ A + Q
    eigP = np.linalg.eigvalsh(0.5 * (P + P.T))
    return {
        "A": A,
        "P": P,
        "residual": float(np.linalg.norm(res) / max(np.linalg.norm(Q), 1e-300)),
        "residual_tol": tol,
        "symmetric": bool(np.allclose(P, P.T, rtol=1e-10, atol=1e-300)),
        "posdef": bool(np.all(eigP > 0)),
        "eigP": eigP.tolist(),
        "lambda_min_Q": float(np.min(np.linalg.eigvalsh(Q))),
    }


def theorem1_check(result) -> dict:
    """Theorem 1 along a simulated run (see the module docstring)."""
    m = from_accumulators(result.acc)
    out = {
        "condition_fraction": float(m.thm1_fraction),
        "v_decrease_fraction": float(m.v_decrease_fraction),
        "e_trend": float(m.e_trend),
    }
    tr = result.traj
    if tr is not None and np.ndim(tr.t) == 1:
        eps = np.abs(np.asarray(tr.u_n_star) - np.asarray(tr.u_NN))
        en = np.asarray(tr.e_norm)
        q = max(1, len(en) // 4)
        out.update(
            eps_abs_median=float(np.median(eps)),
            eps_abs_p95=float(np.percentile(eps, 95)),
            rho_hat_final=float(np.asarray(tr.rho_hat)[-1]),
            e_norm_first_quarter=float(en[:q].mean()),
            e_norm_last_quarter=float(en[-q:].mean()),
        )
    return out


def stability_report(
    controller,
    params: Any,
    world: World,
    result=None,
    forces: tuple[float, ...] = (0.02, 0.1, 0.2),
) -> StabilityReport:
    """Run every check that applies to ``controller``.

    Args:
      controller: controller object.
      params: its parameters (concrete values).
      world: the world (its timing, delay and membrane enter the sampled-loop check).
      result: optional :class:`~jaxforce.simulate.SimResult` for the Theorem 1 checks.
      forces: operating forces, N, for the linearised sampled loop.
    """
    rep = StabilityReport(controller=getattr(controller, "name", str(controller)))
    if isinstance(params, LearningParams):
        g = params.gains
        rep.hurwitz = bool(hurwitz(g))
        mu, alpha, beta = (float(np.asarray(v)) for v in (g.mu, g.alpha, g.beta))
        rep.k_mu, rep.k_beta = (1 + mu) / alpha, beta / alpha
        ly = lyapunov_check(g, params.b_hat, params.q)
        eig = np.linalg.eigvals(ly["A"])
        rep.eig_A = [[float(e.real), float(e.imag)] for e in eig]
        rep.euler_radius = float(np.max(np.abs(np.linalg.eigvals(np.eye(2) + world.Ts * ly["A"]))))
        rep.P, rep.lyap_residual, rep.lyap_tol = ly["P"].tolist(), ly["residual"], ly["residual_tol"]
        rep.P_symmetric, rep.P_posdef, rep.P_eig, rep.lambda_min_Q = (
            ly["symmetric"], ly["posdef"], ly["eigP"], ly["lambda_min_Q"])
        lin_ctrl = compose(Feedback(), name="feedback")
        rep.notes.append("sampled-loop radius computed for the u_F part (learning/adaptive laws frozen)")
    else:
        lin_ctrl = controller
    for F0 in forces:
        radius, settled = sampled_loop_radius(lin_ctrl, params, world, F0)
        rep.loop_radius[float(F0)] = radius
        if not settled:
            rep.notes.append(f"F0 = {F0:g} N: the linear loop had not settled within 1 % after 3 s; "
                             "radius taken at the state reached")
    if result is not None:
        rep.theorem1 = theorem1_check(result)
    return rep
