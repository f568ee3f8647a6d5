"""An independent compiled reference of the default closed loop (numba).

The loop below is written from the spec (``docs/model.md``) and the
paper's equations, not from jaxforce's code: plant (eq. 1) with Stribeck
friction and Bouc-Wen hysteresis, fixed-step RK4 with ``substeps`` steps per
sample; drive ``q(u)`` (saturation, dead zone, DAC); Hunt-Crossley contact
(eq. 2); force sensor with the noise samples passed in, encoder quantisation,
a computational delay of 0 or 1 sample; and the proposed controller:
filtered-difference front end, ``u_F`` (eq. 13), RBFNN with the learning law
(eqs. 16-18, 24), adaptive SMC with projection (eqs. 25, 28, 29).

It is the benchmark's correctness oracle (jaxforce must reproduce its force
trajectory to ~1e-9 relative) and its speed yardstick. Supported worlds: the
``default`` and ``ideal`` presets and anything with the same structure
(Stribeck friction, no amplifier filter, sinusoid reference, delay 0 or 1).

numba is imported lazily, on the first call that needs it.
"""

from __future__ import annotations

import functools
import math

import numpy as np

# Layout of the packed parameter vector (one float64 row per run). The loop
# below indexes it by position (pv[15] is lam, ...), as a compiled kernel would;
# IDX gives the positions by name, and tests/test_bench.py checks the result.
FIELDS = (
    # plant
    "m", "c", "k", "b", "u_max", "u_dz", "dac_step",
    "F_c", "F_s", "v_s", "v_eps", "A_bw", "beta_bw", "gamma_bw", "k_h",
    # membrane, sensors
    "lam", "gamma_hc", "nu", "force_noise", "encoder_res",
    # reference
    "peak", "freq", "offset",
    # controller
    "b_hat", "mu", "alpha", "beta", "fc_F", "fc_x",
    "kappa", "w_max", "scale_x", "scale_v", "scale_F",
    "rho", "rho0", "theta", "v_proj", "boundary",
    "PB0", "PB1", "x0",
)
IDX = {name: i for i, name in enumerate(FIELDS)}


class Unsupported(ValueError):
    """The world or controller has a structure the reference does not implement."""


def _f(a) -> float:
    return float(np.asarray(a))


def lyapunov_pb(mu: float, alpha: float, beta: float, b_hat: float, q: np.ndarray) -> np.ndarray:
    """``P B`` for ``A^T P + P A = -Q`` (eq. 23), solved independently with numpy."""
    k_mu, k_beta = (1.0 + mu) / alpha, beta / alpha
    A = np.array([[-k_mu, -k_beta], [1.0, 0.0]])
    # A^T P + P A = -Q with P symmetric: unknowns p11, p12, p22.
    M = np.array([
        [2 * A[0, 0], 2 * A[1, 0], 0.0],
        [A[0, 1], A[0, 0] + A[1, 1], A[1, 0]],
        [0.0, 2 * A[0, 1], 2 * A[1, 1]],
    ])
    p11, p12, p22 = np.linalg.solve(M, -np.array([q[0], 0.0, q[1]]))
    P = np.array([[p11, p12], [p12, p22]])
    return P @ np.array([b_hat / alpha, 0.0])


def pack(params, world, reference, x0: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Flatten jaxforce parameter objects into the reference's arrays.

    Returns:
      ``(pv, centres, widths, structure)``: the ``(len(FIELDS),)`` parameter
      vector, ``(n, 3)`` RBF centres, ``(n,)`` widths and the structural
      settings (``substeps``, ``delay``, ``Ts``, ``use_nn``, ``use_smc``).

    Raises:
      Unsupported: LuGre friction, the amplifier filter, a non-sinusoid reference.
    """
    p, mem, sens = world.plant, world.membrane, world.sensors
    if p.friction.model != "stribeck":
        raise Unsupported("the reference implements Stribeck friction only")
    if sens.amp_filter:
        raise Unsupported("the reference has no force-amplifier filter")
    if reference.kind != "sinusoid":
        raise Unsupported("the reference implements the sinusoid reference only")
    if world.delay not in (0, 1):
        raise Unsupported("the reference implements a delay of 0 or 1 sample")
    g, rbf, smc = params.gains, params.rbf, params.smc
    vals = dict(
        m=p.m, c=p.c, k=p.k, b=p.b, u_max=p.drive.u_max, u_dz=p.drive.u_dz, dac_step=p.drive.dac_step,
        F_c=p.friction.F_c, F_s=p.friction.F_s, v_s=p.friction.v_s, v_eps=p.friction.v_eps,
        A_bw=p.hysteresis.A, beta_bw=p.hysteresis.beta, gamma_bw=p.hysteresis.gamma, k_h=p.hysteresis.k_h,
        lam=mem.lam, gamma_hc=mem.gamma, nu=mem.nu, force_noise=sens.force_noise, encoder_res=sens.encoder_res,
        peak=reference.peak, freq=reference.freq, offset=reference.offset,
        b_hat=params.b_hat, mu=g.mu, alpha=g.alpha, beta=g.beta, fc_F=params.filters.fc_F, fc_x=params.filters.fc_x,
        kappa=rbf.kappa, w_max=rbf.w_max, scale_x=rbf.scale[0], scale_v=rbf.scale[1], scale_F=rbf.scale[2],
        rho=smc.rho, rho0=smc.rho0, theta=smc.theta, v_proj=smc.v_proj, boundary=smc.boundary,
        x0=x0,
    )
    vals = {k: _f(v) for k, v in vals.items()}
    PB = lyapunov_pb(vals["mu"], vals["alpha"], vals["beta"], vals["b_hat"], np.asarray(params.q, float))
    vals["PB0"], vals["PB1"] = PB
    pv = np.array([vals[name] for name in FIELDS], dtype=np.float64)
    structure = dict(substeps=int(world.substeps), delay=int(world.delay), Ts=float(world.Ts))
    return pv, np.asarray(rbf.centres, np.float64), np.asarray(rbf.widths, np.float64), structure


# The loop in plain Python. Calls between these functions go through the names
# ``hc_force``, ``deriv`` and ``quant``, which :func:`kernels` binds to their
# numba-compiled versions (numba is imported only there).


def _hc_force(x, v, lam, gam, nu):
    # F = max(0, (lam + gam v) x^nu), no force without contact.
    if x <= 0.0:
        return 0.0
    xn = x**nu
    return max(0.0, xn * (lam + gam * v))


def _deriv(x, v, z, u_drv, pv):
    # Paper eq. 1 with f_n = Stribeck friction + Bouc-Wen hysteresis.
    F = hc_force(x, v, pv[15], pv[16], pv[17])
    g = pv[7] + (pv[8] - pv[7]) * math.exp(-((v / pv[9]) ** 2))
    f_n = g * math.tanh(v / pv[10]) + pv[14] * z
    a = (pv[3] * u_drv - F - pv[1] * v - pv[2] * x - f_n) / pv[0]
    dz = pv[11] * v - pv[12] * abs(v) * z - pv[13] * v * abs(z)
    return v, a, dz


def _quant(y, step):
    if step > 0.0:
        return np.round(y / step) * step
    return y


def _run(pv, centres, widths, noise, n_steps, substeps, delay, Ts, out_F, record):
    """One closed-loop run; fills ``out_F`` (true force per step) when ``record``.

    Returns ``(n_ok, sum_e2, sum_abs_e, max_abs_e)`` over the steps before
    a divergence (non-finite state or |F| > 50 N), like jaxforce's sums.
    """
    n_rbf = centres.shape[0]
    h = Ts / substeps
    two_pi = 2.0 * math.pi
    # state
    x = pv[41]
    v = 0.0
    z = 0.0
    amp = hc_force(x, v, pv[15], pv[16], pv[17])
    w = np.zeros(n_rbf + 1)
    phi = np.empty(n_rbf + 1)
    rho_hat = pv[35]
    dF_prev = 0.0
    dF = 0.0
    dx_prev = 0.0
    dxf = 0.0
    primed = 0.0
    ie = 0.0
    u_queue = 0.0
    a_F = 1.0 - math.exp(-two_pi * pv[27] * Ts)
    a_x = 1.0 - math.exp(-two_pi * pv[28] * Ts)
    half = 0.5 * pv[20]
    om = two_pi * pv[21]
    denom = pv[37] ** 2 + 2.0 * pv[37] * pv[36]
    n_ok = 0
    sum_e2 = 0.0
    sum_abs_e = 0.0
    max_abs_e = 0.0
    for k in range(n_steps):
        t = k * Ts
        F_true = hc_force(x, v, pv[15], pv[16], pv[17])
        # sensors: force = amplifier output (= true force) + noise; quantised encoder
        Fm = amp + pv[18] * noise[k]
        xm = quant(x, pv[19])
        F_d = pv[22] + half * (1.0 - math.cos(om * t))
        dF_d = half * om * math.sin(om * t)
        # front end: filtered backward differences, error integral
        dF = dF + a_F * (primed * (Fm - dF_prev) / Ts - dF)
        dxf = dxf + a_x * (primed * (xm - dx_prev) / Ts - dxf)
        dF_prev = Fm
        dx_prev = xm
        primed = 1.0
        e = F_d - Fm
        ie = ie + Ts * e
        de = dF_d - dF
        s = e * pv[39] + ie * pv[40]
        # u_F (eq. 13)
        u = (F_d + pv[24] * e + pv[25] * de + pv[26] * ie) / pv[23]
        # RBFNN (eqs. 16-18) and learning law (eq. 24)
        z0 = xm / pv[31]
        z1 = dxf / pv[32]
        z2 = dF / pv[33]
        phi[0] = 1.0
        u_nn = w[0]
        for i in range(n_rbf):
            d0 = z0 - centres[i, 0]
            d1 = z1 - centres[i, 1]
            d2 = z2 - centres[i, 2]
            wi = widths[i]
            phi[i + 1] = math.exp(-(d0 * d0 + d1 * d1 + d2 * d2) / (wi * wi))
            u_nn += w[i + 1] * phi[i + 1]
        gain = Ts * pv[29] * s
        for i in range(n_rbf + 1):
            w[i] = min(max(w[i] + gain * phi[i], -pv[30]), pv[30])
        # adaptive SMC with projection (eqs. 25, 28, 29)
        if pv[38] > 0.0:
            sg = math.tanh(s / pv[38])
        else:
            sg = (s > 0.0) - (s < 0.0)
        u_s = rho_hat * sg
        ph = pv[34] * abs(s)
        l_ = (rho_hat * rho_hat - pv[36] * pv[36]) / denom
        if l_ > 0.0 and 2.0 * rho_hat / denom * ph > 0.0:
            ph = (1.0 - l_) * ph
        rho_hat = min(max(rho_hat + Ts * ph, 0.0), pv[36] + pv[37])
        u = u + u_nn + u_s
        # one-sample computational delay, then the drive q(u)
        if delay == 1:
            u_app = u_queue
            u_queue = u
        else:
            u_app = u
        sat = min(max(u_app, -pv[4]), pv[4])
        dzn = max(abs(sat) - pv[5], 0.0)
        u_drv = quant(math.copysign(dzn, sat) if sat != 0.0 else 0.0, pv[6])
        # plant: RK4 substeps under zero-order hold
        xn, vn, zn = x, v, z
        for _ in range(substeps):
            k1x, k1v, k1z = deriv(xn, vn, zn, u_drv, pv)
            k2x, k2v, k2z = deriv(xn + 0.5 * h * k1x, vn + 0.5 * h * k1v, zn + 0.5 * h * k1z, u_drv, pv)
            k3x, k3v, k3z = deriv(xn + 0.5 * h * k2x, vn + 0.5 * h * k2v, zn + 0.5 * h * k2z, u_drv, pv)
            k4x, k4v, k4z = deriv(xn + h * k3x, vn + h * k3v, zn + h * k3z, u_drv, pv)
            xn = xn + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            vn = vn + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
            zn = zn + h / 6.0 * (k1z + 2.0 * k2z + 2.0 * k3z + k4z)
        F_new = hc_force(xn, vn, pv[15], pv[16], pv[17])
        if record:
            out_F[k] = F_true
        err = F_d - F_true
        n_ok += 1
        sum_e2 += err * err
        sum_abs_e += abs(err)
        max_abs_e = max(max_abs_e, abs(err))
        if not (math.isfinite(xn) and math.isfinite(vn) and math.isfinite(zn) and math.isfinite(u)) or abs(F_new) > 50.0:
            if record:
                for j in range(k + 1, n_steps):
                    out_F[j] = F_true
            break
        x, v, z = xn, vn, zn
        amp = F_new
    return n_ok, sum_e2, sum_abs_e, max_abs_e


@functools.lru_cache(maxsize=None)
def kernels():
    """Compile (once per process) and return ``(run_one, run_batch)``.

    ``run_one(pv, centres, widths, noise, substeps, delay, Ts) -> F (n_steps,)``;
    ``run_batch(PV, centres, widths, noise, substeps, delay, Ts) -> (N, 4)``
    sums ``(n_ok, sum_e2, sum_abs_e, max_abs_e)``, runs spread over threads with
    ``numba.prange``.

    Raises:
      ImportError: numba is not installed (``pip install jaxforce[bench]``).
    """
    import numba

    jit = functools.partial(numba.njit, cache=True, fastmath=False, error_model="numpy")
    names: dict = {}
    names["hc_force"] = jit(inline="always")(_with_globals(_hc_force, names))
    names["quant"] = jit(inline="always")(_with_globals(_quant, names))
    names["deriv"] = jit(inline="always")(_with_globals(_deriv, names))
    run_j = jit()(_with_globals(_run, names))

    @jit()
    def run_one(pv, centres, widths, noise, substeps, delay, Ts):
        out = np.empty(noise.shape[0])
        run_j(pv, centres, widths, noise, noise.shape[0], substeps, delay, Ts, out, True)
        return out

    @jit(parallel=True)
    def run_batch(PV, centres, widths, noise, substeps, delay, Ts):
        n = PV.shape[0]
        res = np.empty((n, 4))
        dummy = np.empty(1)
        for i in numba.prange(n):
            r = run_j(PV[i], centres, widths, noise[i], noise.shape[1], substeps, delay, Ts, dummy, False)
            res[i, 0] = r[0]
            res[i, 1] = r[1]
            res[i, 2] = r[2]
            res[i, 3] = r[3]
        return res

    return run_one, run_batch


def _with_globals(fn, names: dict):
    """A copy of ``fn`` whose globals also hold ``names`` (so numba resolves the jitted helpers)."""
    import types

    glb = dict(fn.__globals__)
    glb.update(names)
    glb["math"] = math
    glb["np"] = np
    return types.FunctionType(fn.__code__, glb, fn.__name__, fn.__defaults__, fn.__closure__)


def simulate_force(params, world, reference, noise: np.ndarray, x0: float = 0.0) -> np.ndarray:
    """True-force trajectory ``F(t_k)`` of one run, N, shape ``(n_steps,)``."""
    pv, cen, wid, st = pack(params, world, reference, x0)
    run_one, _ = kernels()
    return run_one(pv, cen, wid, np.ascontiguousarray(noise, np.float64), st["substeps"], st["delay"], st["Ts"])


def simulate_batch(PV: np.ndarray, centres, widths, noise: np.ndarray, structure: dict) -> np.ndarray:
    """Sums ``(n_ok, sum_e2, sum_abs_e, max_abs_e)`` of ``N`` runs, shape ``(N, 4)`` (``numba.prange``)."""
    _, run_batch = kernels()
    return run_batch(
        np.ascontiguousarray(PV, np.float64), centres, widths, np.ascontiguousarray(noise, np.float64),
        structure["substeps"], structure["delay"], structure["Ts"],
    )
