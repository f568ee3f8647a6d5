"""Stability checks of the paper's conditions, as a report with one verdict per condition.

Each verdict is pass / FAIL / n/a (not applicable or not evaluated); the
report is OK only when every evaluated verdict passes.

* ``property1`` (**Property 1, Hurwitz**): ``s^2 + k_mu s + k_beta`` with
  ``k_mu = (1 + mu)/alpha``, ``k_beta = beta/alpha`` (eq. 23) is Hurwitz.
* ``lyapunov``: ``P`` solving ``A^T P + P A = -Q`` is symmetric, positive
  definite and its relative residual is within ``lyap_tol``.
* ``euler``: the error model (23) as the controller discretises it (forward
  Euler at ``Ts``: ``e_{k+1} = (I + Ts A) e_k``) has spectral radius < 1.
* ``sampled_loop``: the *sampled closed loop* as actually implemented (plant,
  contact, zero-order hold, RK4 substeps, delay, the controller's filters and
  integrator), linearised at each operating force ``F0``
  (:mod:`jaxforce.analysis.certificate`, the same computation as the tuning
  certificate), has spectral radius < 1 at every ``F0``.
* ``theorem1`` (**Theorem 1 along a run**, given a simulation result of a
  controller with the adaptive SMC): because the simulator knows the true
  plant it computes the ideal ``u_n*`` of eq. 12 at every step; the residual
  ``eps = u_n* - u_NN`` feeds the error dynamics (eq. 23). The theorem's
  hypothesis ``rho_hat >= Delta_u`` is checked conservatively as
  ``rho_hat >= |eps|``; the verdict passes when it holds on at least
  ``theorem1_min_fraction`` of the steps (default
  :data:`THEOREM1_MIN_FRACTION`: the hypothesis must hold along the run,
  not on a few steps). A run that diverged FAILS it whatever the share (the
  theorem is about a bounded error). Also reported, not judged: the fraction of those
  steps after which ``V_e = e^T P e / 2`` decreased, and the trend of ``||e||``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..controllers.compose import LearningParams
from ..controllers.feedback import FeedbackGains, check_hurwitz, error_model, hurwitz  # noqa: F401 (check_hurwitz: re-exported)
from ..controllers.lyapunov import solve_lyapunov
from ..controllers.smc import SMC
from ..paths import leaf_paths, set_paths
from ..arguments import check_controller, check_params, check_world, describe
from ..validation import ParameterError, check_range
from ..world.presets import World
from .certificate import FORCES, SETTLE, check_force, is_linear, linear_part, linearise, settled as _settled
from .metrics import from_accumulators

CERTIFICATE_VERDICTS = ("property1", "lyapunov", "sampled_loop", "theorem1")
"""The verdicts of :func:`stability_report` that certify gains (where they apply): the tuner's certificate
(``tuning.certify``) and ``jaxforce export``'s check. Not ``euler``: the Euler discretisation of the
continuous error model approximates the loop whose exact discrete-time test, the sampled-loop radius of
the loop as implemented, is in the certificate; it stays in the report."""


def theorem1_applies(controller: Any) -> bool:
    """Whether ``controller`` has the adaptive SMC that Theorem 1 (and its condition fraction) is about."""
    return any(isinstance(p, SMC) for p in getattr(controller, "pieces", ()))


def exact_sign(params: Any) -> Any:
    """``params`` with the exact sign (SMC boundary layer ``smc.boundary = 0``) where they have one: the gains
    as they are certified and run on hardware."""
    if "smc.boundary" in leaf_paths(params):
        return set_paths(params, {"smc.boundary": 0.0})
    return params

THEOREM1_MIN_FRACTION = 0.95
"""Default pass criterion of the Theorem 1 verdict: share of steps with ``rho_hat >= |eps|``."""

VERDICTS = {
    "property1": "Property 1 (Hurwitz)",
    "lyapunov": "Lyapunov solution P",
    "euler": "error model, Euler at Ts",
    "sampled_loop": "sampled closed loop",
    "theorem1": "Theorem 1 along the run",
}
"""Verdict key -> label, in the report's order."""


def sampled_loop_radius(controller, params, world: World, F0: float, settle: float | None = None) -> tuple[float, bool]:
    """Spectral radius of the linearised sampled closed loop of ``controller`` at constant force ``F0`` N.

    ``controller`` is linearised as given (the report passes its
    :func:`~jaxforce.analysis.certificate.linear_part`) at the operating point of
    :func:`jaxforce.analysis.certificate.linearise` (``settle = None``: the solved
    equilibrium of a linear control law, else the state after 3 s).

    Returns:
      ``(radius, settled)``: ``settled`` is False when the operating point is not
      within 1 % of ``F0`` (a nonlinear loop that had not settled, lost contact or
      diverged); the radius is then at least ``1 + |F_eq / F0 - 1|``, so the
      verdict fails. A non-finite Jacobian gives ``inf``.
    """
    radius, F_eq = linearise(controller, params, world, F0, settle)
    ok = bool(_settled(F_eq, float(F0)))
    return float(radius), ok and bool(np.isfinite(float(radius)))


def _mark(v: bool | None) -> str:
    return "n/a" if v is None else ("pass" if v else "FAIL")


@dataclasses.dataclass
class StabilityReport:
    """Result of :func:`stability_report`: one verdict per condition (:data:`VERDICTS`), ``ok`` their conjunction.

    Attributes:
      controller: controller name.
      hurwitz: Property 1 holds (None if the controller has no ``u_F`` gains).
      k_mu, k_beta: coefficients of the characteristic polynomial.
      eig_A: eigenvalues of ``A`` (eq. 23), as ``[re, im]`` pairs.
      euler_radius: spectral radius of ``I + Ts A`` (error model as discretised).
      loop_radius: ``{F0: spectral radius}`` of the linearised sampled closed loop (where the loop does
        not reach ``F0``, the penalty ``1 + |F_eq / F0 - 1|`` instead: :func:`jaxforce.analysis.certificate.linearise`).
      loop_settled: ``{F0: bool}``, whether the loop reached ``F0`` (its radius is an eigenvalue's modulus).
      P: Lyapunov solution; ``lyap_residual``: ``||A^T P + P A + Q|| / ||Q||``;
      P_symmetric, P_posdef, P_eig, lambda_min_Q: its properties.
      theorem1: dict of the trajectory checks (None without a simulation result).
      theorem1_applies: the controller has the adaptive SMC that Theorem 1 is about.
      theorem1_min_fraction: pass criterion of the Theorem 1 verdict.
      notes: human-readable remarks.
    """

    controller: str
    hurwitz: bool | None = None
    k_mu: float | None = None
    k_beta: float | None = None
    eig_A: list | None = None
    euler_radius: float | None = None
    loop_radius: dict = dataclasses.field(default_factory=dict)
    loop_settled: dict = dataclasses.field(default_factory=dict)
    P: list | None = None
    lyap_residual: float | None = None
    lyap_tol: float = 1e-9
    P_symmetric: bool | None = None
    P_posdef: bool | None = None
    P_eig: list | None = None
    lambda_min_Q: float | None = None
    theorem1: dict | None = None
    theorem1_applies: bool = False
    theorem1_min_fraction: float = THEOREM1_MIN_FRACTION
    notes: list = dataclasses.field(default_factory=list)

    @property
    def verdicts(self) -> dict[str, bool | None]:
        """``{key: True (pass) / False (FAIL) / None (n/a)}`` for every key of :data:`VERDICTS`."""
        lyap = None
        if self.hurwitz is not None:
            lyap = bool(self.P_symmetric) and bool(self.P_posdef) and (
                self.lyap_residual is not None and self.lyap_residual <= self.lyap_tol)
        radii = list(self.loop_radius.values())
        thm = None
        if self.theorem1 is not None and self.theorem1_applies:
            thm = (self.theorem1.get("diverged_step") is None
                   and bool(self.theorem1["condition_fraction"] >= self.theorem1_min_fraction))
        return {
            "property1": self.hurwitz,
            "lyapunov": lyap,
            "euler": None if self.euler_radius is None else bool(self.euler_radius < 1.0),
            "sampled_loop": bool(all(r < 1.0 for r in radii)) if radii else None,
            "theorem1": thm,
        }

    @property
    def discrete_stable(self) -> bool:
        """The discrete-time verdicts (``euler``, ``sampled_loop``) pass where evaluated."""
        v = self.verdicts
        return v["euler"] is not False and v["sampled_loop"] is not False

    @property
    def failed(self) -> list[str]:
        """Keys of the verdicts that FAIL."""
        return [k for k, v in self.verdicts.items() if v is False]

    @property
    def ok(self) -> bool:
        """Every evaluated verdict passes (n/a verdicts do not count)."""
        return not self.failed

    def as_dict(self) -> dict:
        """JSON view (``metrics.json``): the fields, ``verdicts`` (true / false / null), ``failed``, ``ok``."""
        d = dataclasses.asdict(self)
        d["loop_radius"] = {f"{k:g}": v for k, v in self.loop_radius.items()}
        d["loop_settled"] = {f"{k:g}": v for k, v in self.loop_settled.items()}
        d["verdicts"] = self.verdicts
        d["failed"] = self.failed
        d["discrete_stable"] = self.discrete_stable
        d["ok"] = self.ok
        return d

    def table(self) -> str:
        """A plain-text summary for the CLI: the overall result, then one line per verdict."""
        v = self.verdicts
        yes = lambda b: "n/a" if b is None else ("yes" if b else "NO")
        head = "OK" if self.ok else "NOT OK (FAIL: " + ", ".join(VERDICTS[k] for k in self.failed) + ")"
        rows = [f"stability report: {self.controller}  ->  {head}"]
        line = lambda key, text: rows.append(f"  [{_mark(v[key]):>4}] {VERDICTS[key]}: {text}")
        if self.hurwitz is not None:
            eig = ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in self.eig_A)
            line("property1", f"s^2 + {self.k_mu:.4g} s + {self.k_beta:.4g} Hurwitz {yes(self.hurwitz)}; eig(A): {eig}")
            line("lyapunov", f"residual {self.lyap_residual:.2e} (tol {self.lyap_tol:.0e}), symmetric "
                             f"{yes(self.P_symmetric)}, P > 0 {yes(self.P_posdef)} (eig "
                             f"{', '.join(f'{e:.4g}' for e in self.P_eig)}), lambda_min(Q) = {self.lambda_min_Q:.4g}")
            line("euler", f"spectral radius {self.euler_radius:.6f} (< 1 required)")
        else:
            for key in ("property1", "lyapunov", "euler"):
                line(key, "not applicable (no u_F gains)")
        if self.loop_radius:
            radii = "; ".join(f"F0 = {F0:g} N: {r:.6f}" + ("" if self.loop_settled.get(F0, True) else
                                                            " (not reached: penalty, not an eigenvalue)")
                              for F0, r in self.loop_radius.items())
            line("sampled_loop", f"spectral radius {radii} (< 1 required at every F0)")
        else:
            line("sampled_loop", "not evaluated (no operating force)")
        if self.theorem1:
            t = self.theorem1
            text = (f"rho_hat >= |eps| on {100 * t['condition_fraction']:.1f} % of steps "
                    f"(>= {100 * self.theorem1_min_fraction:.0f} % required); V_e decreased after "
                    f"{100 * t['v_decrease_fraction']:.1f} % of those; ||e|| trend {t['e_trend']:+.3g} /s")
            if t.get("diverged_step") is not None:
                text = f"the run diverged at step {t['diverged_step']}; before it: " + text
            if not self.theorem1_applies:
                text = "not applicable (no adaptive SMC); " + text
            line("theorem1", text)
            if "eps_abs_p95" in t:
                rows.append(f"         |eps| median {t['eps_abs_median']:.4g} V, 95th pct {t['eps_abs_p95']:.4g} V; "
                            f"final rho_hat {t['rho_hat_final']:.4g} V")
        else:
            line("theorem1", "not evaluated (no simulation result)")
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
    from .status import is_diverged

    m = from_accumulators(result.acc)
    code, step = (np.asarray(a) for a in (result.status.code, result.status.step))
    out = {
        "condition_fraction": float(m.thm1_fraction),
        "v_decrease_fraction": float(m.v_decrease_fraction),
        "e_trend": float(m.e_trend),
        "diverged_step": int(step.min()) if np.any(is_diverged(code)) else None,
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


def _check_report(controller, params, world: World, forces, theorem1_min_fraction) -> None:
    """The argument checks of :func:`stability_report` (those of :func:`jaxforce.simulate` for the same arguments)."""
    check_controller(controller, "stability_report")
    check_params(controller, params, "stability_report")
    check_world(world, "stability_report")
    listed = isinstance(forces, Sequence) and not isinstance(forces, (str, bytes))
    if not (listed or isinstance(forces, (np.ndarray, jax.Array)) and np.ndim(forces) == 1):
        example = f"({forces!r},)" if isinstance(forces, (int, float)) else "(0.05, 0.1)"
        raise ParameterError(f"stability_report: forces: got {describe(forces)}; allowed: a sequence of operating "
                             f"forces in (0, 10] N, e.g. {example}")
    for i, F0 in enumerate(forces):
        if isinstance(F0, bool) or not isinstance(F0, (int, float, np.number, np.ndarray, jax.Array)) or np.ndim(F0):
            raise ParameterError(f"stability_report: forces[{i}]: got {describe(F0)}; allowed: a number in (0, 10] N")
        check_force("stability_report", f"forces[{i}]", F0)  # loop_radius's range
    check_range("stability_report", "theorem1_min_fraction", theorem1_min_fraction, 0.0, 1.0)


def stability_report(
    controller,
    params: Any,
    world: World,
    result=None,
    forces: tuple[float, ...] = FORCES,
    theorem1_min_fraction: float = THEOREM1_MIN_FRACTION,
) -> StabilityReport:
    """Run every check that applies to ``controller``.

    Args:
      controller: controller object.
      params: its parameters (concrete values).
      world: the world (its timing, delay and membrane enter the sampled-loop check).
      result: optional :class:`~jaxforce.simulate.SimResult` for the Theorem 1 verdict.
      forces: operating forces, N, for the linearised sampled loop: a sequence (empty: the verdict is
        n/a) of finite forces in ``(0, 10]`` N, the range of :func:`~jaxforce.analysis.certificate.loop_radius`
        (the Hunt-Crossley stiffness vanishes at 0 N: there is no loop to linearise).
      theorem1_min_fraction: pass criterion of the Theorem 1 verdict, in ``[0, 1]``.

    Raises:
      ParameterError: a controller, world or params of the wrong kind, a force outside ``(0, 10]`` N or
        not finite, or ``theorem1_min_fraction`` outside ``[0, 1]``; before anything is linearised.
    """
    _check_report(controller, params, world, forces, theorem1_min_fraction)
    rep = StabilityReport(controller=getattr(controller, "name", str(controller)),
                          theorem1_min_fraction=float(theorem1_min_fraction))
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
        rep.notes.append("sampled-loop radius computed for the u_F part (learning/adaptive laws frozen)")
    lin_ctrl = linear_part(controller, params)
    for F0 in forces:
        radius, settled = sampled_loop_radius(lin_ctrl, params, world, F0)
        rep.loop_radius[float(F0)] = radius
        rep.loop_settled[float(F0)] = bool(settled)
        if not settled:
            how = "its equilibrium solve did not converge" if is_linear(lin_ctrl) else f"it had not settled after {SETTLE:g} s"
            rep.notes.append(f"F0 = {F0:g} N: the linearised loop is not within 1 % of F0 ({how}); "
                             "its radius is taken as at least 1 + the relative force error: not certified")
    rep.theorem1_applies = theorem1_applies(controller)
    if result is not None:
        rep.theorem1 = theorem1_check(result)
        if not rep.theorem1_applies:
            rep.notes.append("Theorem 1 concerns the adaptive SMC, which this controller lacks: verdict n/a")
    return rep
