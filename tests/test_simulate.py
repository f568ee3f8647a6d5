import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.controllers.compose import Composed
from jaxforce.reference import paper_duration
from jaxforce.simulate import NONFINITE
from tests.helpers import assert_tree_allclose

CTRL = jf.controller("proposed")
P0 = CTRL.default_params()
W0 = jf.world()
REF = jf.sinusoid(0.5)


N = 400  # one step count for most tests: one compilation shared by them


def _sim(params=P0, world=W0, ref=REF, key=None, n=N, **kw):
    return jf.simulate(CTRL, params, world, ref, key if key is not None else jax.random.PRNGKey(1), n_steps=n, **kw)


def test_trajectory_fields_and_shapes():
    r = _sim()
    assert r.traj.F.shape == (N,)
    for name in ("t", "F_d", "F", "F_meas", "x", "v", "u", "u_F", "u_NN", "u_s", "rho_hat", "w_norm", "s", "u_n_star"):
        assert np.all(np.isfinite(np.asarray(getattr(r.traj, name)))), name
    np.testing.assert_allclose(r.traj.u, r.traj.u_F + r.traj.u_NN + r.traj.u_s, atol=1e-12)
    assert int(r.status.code) == 0 and int(r.status.step) == -1


def test_jit_equals_eager():
    fast = _sim(n=12)
    with jax.disable_jit():
        slow = _sim(n=12)
    assert_tree_allclose(fast.traj, slow.traj, rtol=1e-9, atol=1e-13)


def test_vmap_equals_python_loop():
    mus = jnp.array([5.0, 10.0, 20.0])
    lams = jnp.array([1e4, 2e4, 5e4])
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(3))

    def one(mu, lam, key):
        p = P0.replace(gains=P0.gains.replace(mu=mu))
        w = W0.replace(membrane=W0.membrane.replace(lam=lam))
        return _sim(p, w, key=key).traj

    batched = jax.vmap(one)(mus, lams, keys)
    for i in range(3):
        single = one(mus[i], lams[i], keys[i])
        assert_tree_allclose(jax.tree_util.tree_map(lambda a: a[i], batched), single, rtol=1e-9, atol=1e-13)


def test_delay_shifts_applied_input():
    r = _sim()
    np.testing.assert_array_equal(np.asarray(r.traj.u_applied)[1:], np.asarray(r.traj.u)[:-1])
    r0 = _sim(world=W0.replace(delay=0))
    np.testing.assert_array_equal(r0.traj.u_applied, r0.traj.u)


def test_no_retrace_on_new_values():
    traces = []

    @dataclasses.dataclass(frozen=True)
    class Counting(Composed):
        def step(self, *a):
            traces.append(1)
            return super().step(*a)

    c = Counting(jf.controller("proposed").pieces)
    for mu, lam in ((10.0, 2e4), (12.0, 3e4), (7.0, 1.5e4)):
        p = P0.replace(gains=P0.gains.replace(mu=jnp.asarray(mu)))
        w = W0.replace(membrane=W0.membrane.replace(lam=jnp.asarray(lam)))
        jf.simulate(c, p, w, REF, jax.random.PRNGKey(0), n_steps=20).acc.n.block_until_ready()
    assert len(traces) == 1


def _loss(p, w, n=300):
    r = jf.simulate(CTRL, p, w, REF, jax.random.PRNGKey(0), n_steps=n)
    return jf.metrics(r).rmse


# (name, getter on (params, membrane), finite-difference step)
FD_CASES = [
    ("mu", lambda t: t[0].gains.mu, 1e-4),
    ("alpha", lambda t: t[0].gains.alpha, 1e-7),
    ("beta", lambda t: t[0].gains.beta, 1e-2),
    ("kappa", lambda t: t[0].rbf.kappa, 1.0),
    ("rho", lambda t: t[0].smc.rho, 0.1),
    ("centre[13,1]", lambda t: t[0].rbf.centres[13, 1], 1e-5),
    ("width[4]", lambda t: t[0].rbf.widths[4], 1e-5),
    ("lambda", lambda t: t[1].lam, 1.0),
    ("nu", lambda t: t[1].nu, 1e-5),
]


def test_gradients_match_central_finite_differences():
    """Reverse-mode gradient of the RMSE w.r.t. gains, an RBF centre and width, and membrane
    parameters equals central finite differences (float64; ideal world, smoothed SMC sign)."""
    p = P0.replace(smc=P0.smc.replace(boundary=1e-5, rho=2e4), rbf=P0.rbf.replace(kappa=2e5))
    p = jax.tree_util.tree_map(lambda a: jnp.asarray(a, float), p)
    w = jf.world("ideal")
    tree = (p, jax.tree_util.tree_map(lambda a: jnp.asarray(a, float), w.membrane))
    loss = jax.jit(lambda t: _loss(t[0], w.replace(membrane=t[1])))
    grads = jax.jit(jax.grad(lambda t: _loss(t[0], w.replace(membrane=t[1]))))(tree)
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    for name, get, eps in FD_CASES:
        g = float(get(grads))
        # perturb exactly the selected element: a one-hot tangent built through the same getter
        onehot = jax.grad(lambda t: get(t))(tree)
        plus = jax.tree_util.tree_map(lambda a, d: a + eps * d, tree, onehot)
        minus = jax.tree_util.tree_map(lambda a, d: a - eps * d, tree, onehot)
        fd = float((loss(plus) - loss(minus)) / (2 * eps))
        assert np.isfinite(g), name
        assert g == pytest.approx(fd, rel=5e-3, abs=1e-12), (name, g, fd)
        assert abs(g) > 0, name  # each of these parameters does move the loss


def test_gradients_finite_in_default_world_with_checkpoint():
    def f(mu, checkpoint):
        p = P0.replace(gains=P0.gains.replace(mu=mu))
        r = jf.simulate(CTRL, p, W0, REF, jax.random.PRNGKey(0), n_steps=N,
                        options=jf.SimOptions(record=False, checkpoint=checkpoint))
        return jf.metrics(r).rmse

    g1 = jax.jit(jax.grad(f), static_argnums=1)(10.0, True)
    g2 = jax.jit(jax.grad(f), static_argnums=1)(10.0, False)
    assert np.isfinite(float(g1)) and float(g1) != 0.0
    np.testing.assert_allclose(g1, g2, rtol=1e-9)


def test_metrics_from_sums_match_trajectory():
    r = _sim()
    m = jf.metrics(r)
    e = np.asarray(r.traj.F_d - r.traj.F)
    np.testing.assert_allclose(m.rmse, np.sqrt(np.mean(e**2)), rtol=1e-10)
    np.testing.assert_allclose(m.mae, np.mean(np.abs(e)), rtol=1e-10)
    np.testing.assert_allclose(m.maxae, np.max(np.abs(e)), rtol=1e-12)
    np.testing.assert_allclose(m.effort_nn, np.sum(np.abs(r.traj.u_NN)), rtol=1e-10)
    np.testing.assert_allclose(m.effort_s, np.sum(np.abs(r.traj.u_s)), rtol=1e-10)
    cond = np.asarray(r.traj.rho_hat) >= np.abs(np.asarray(r.traj.u_n_star - r.traj.u_NN))
    np.testing.assert_allclose(m.thm1_fraction, cond.mean(), rtol=1e-12)


def test_effort_window_is_first_five_seconds():
    r = jf.simulate(CTRL, P0, W0, jf.sinusoid(0.2), duration=6.0)
    m = jf.metrics(r)
    np.testing.assert_allclose(m.effort_nn, np.sum(np.abs(np.asarray(r.traj.u_NN)[:5000])), rtol=1e-10)


@pytest.mark.parametrize("preset", ["ideal", "default"])
def test_u_n_star_is_the_ideal_input_of_eq12(preset):
    # eq. 12 evaluated term by term on the recorded true state: b u_n* = m x'' + c x' + k x + f_n, with
    # x'' from the plant's own eq. 1 (the simulator uses the equivalent b q(u) - F)
    from jaxforce.world import plant as plant_mod

    w = jf.world(preset)
    p = w.plant
    r = jf.simulate(CTRL, P0, w, REF, n_steps=N)
    tr = r.traj
    q = jf.drive_output(tr.u_applied, p.drive)
    z = jnp.zeros_like(tr.x)
    # the recorded trajectory has no Bouc-Wen state: take it from a replay of the plant with the same inputs
    def period(ps, qk):
        out = ps.z_bw
        ps = jax.lax.fori_loop(0, w.substeps, lambda _, y: plant_mod.step(y, qk, w.Ts / w.substeps, p, w.membrane), ps)
        return ps, (out, ps.x)

    _, (zbw, x_next) = jax.jit(lambda q_: jax.lax.scan(period, plant_mod.initial_state(tr.x[0]), q_))(q)
    np.testing.assert_allclose(x_next[:-1], tr.x[1:], rtol=0, atol=1e-15)  # the replay is the same run
    s = plant_mod.PlantState(tr.x, tr.v, zbw, z)
    a = plant_mod.acceleration(s, q, p, w.membrane)
    expected = (p.m * a + p.c * tr.v + p.k * tr.x + plant_mod.nonlinear_force(s, p)) / p.b
    np.testing.assert_allclose(tr.u_n_star, expected, atol=1e-9)


@pytest.mark.parametrize("freq", [0.2, 0.5, 1.0])
def test_default_controller_tracks_paper_references(freq):
    """Bound: the paper's own hardware result for the proposed controller (Table I),
    RMSE 0.0032 / 0.0065 / 0.0095 N, and its safety criterion MaxAE < 10 % of 0.2 N.
    The simulated default world (spec) is meant to be no harder than the hardware,
    so the shipped defaults must do at least as well, averaged over 3 noise seeds."""
    paper_rmse = {0.2: 0.0032, 0.5: 0.0065, 1.0: 0.0095}[freq]
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(3))
    r = jax.vmap(lambda k: jf.simulate(CTRL, P0, W0, jf.sinusoid(freq), k, duration=paper_duration(freq),
                                        options=jf.SimOptions(record=False)))(keys)
    m = jf.metrics(r)
    assert np.all(np.asarray(r.status.code) == 0)
    assert float(np.mean(m.rmse)) < paper_rmse
    assert float(np.max(m.maxae)) < 0.1 * 0.2


def test_out_of_contact_start_and_preload():
    r = jf.simulate(CTRL, P0, W0, jf.sinusoid(0.5, offset=0.05), x0=-2e-4, duration=2.0)
    F = np.asarray(r.traj.F)
    assert F[0] == 0.0 and np.all(F[:5] == 0.0)  # starts out of contact
    t = np.asarray(r.traj.t)
    assert np.all(F[t > 1.0] > 0.0)  # the preload keeps contact once reached
    assert float(jf.metrics(r).rmse) < 0.02


@pytest.mark.parametrize("kind", ["step", "ramp", "chirp"])
def test_other_references_run(kind):
    ref = jf.Reference(kind=kind, peak=0.1, offset=0.02, t0=0.2, rise=0.5, freq=0.2, freq_end=2.0, sweep=2.0)
    r = jf.simulate(CTRL, P0, W0, ref, duration=2.0, x0=0.0)
    assert int(r.status.code) == 0
    e = np.abs(np.asarray(r.traj.F_d - r.traj.F))[np.asarray(r.traj.t) > 1.5]
    assert e.mean() < 0.01


def test_divergence_is_reported_with_step_and_element():
    # without saturation an over-aggressive loop grows without bound under the one-sample delay
    w = W0.replace(plant=W0.plant.replace(drive=W0.plant.drive.replace(u_max=1e9)))
    mus = jnp.array([10.0, 1000.0])
    r = jax.vmap(lambda mu: jf.simulate(CTRL, P0.replace(gains=P0.gains.replace(mu=mu)), w, REF, n_steps=N,
                                         options=jf.SimOptions(record=False)))(mus)
    code, step = np.asarray(r.status.code), np.asarray(r.status.step)
    assert code[0] == 0 and step[0] == -1
    assert code[1] != 0 and 0 <= step[1] < N
    bad = jf.diverged(r.status)
    assert [(idx, st) for idx, st, _ in bad] == [((1,), int(step[1]))]
    with pytest.raises(jf.SimulationDiverged, match=r"element \(1,\).*step"):
        jf.raise_if_diverged(r.status, Ts=1e-3)
    # the state is frozen at the divergence: statistics stay finite and count only the steps before it
    m = jf.metrics(r)
    assert np.all(np.isfinite(np.asarray(m.rmse)))
    # samples 0..step were taken from a finite state; the divergence shows at the end of `step`
    assert float(r.acc.n[1]) == step[1] + 1 and float(r.acc.n[0]) == N


@pytest.mark.parametrize("runs,hints", [(4, False), (4, True), (40, False)])
def test_nonfinite_rbf_weights_stop_their_run_only(runs, hints):
    # A NaN learning rate makes only the new RBF weights non-finite at step 0 (u uses the old,
    # zero weights): the finiteness test of the batched state must see it in that run alone.
    kappa = jnp.full((runs,), P0.rbf.kappa).at[1].set(jnp.nan)
    r = jax.vmap(lambda k: jf.simulate(CTRL, P0.replace(rbf=P0.rbf.replace(kappa=k)), W0, REF, n_steps=50,
                                        options=jf.SimOptions(record=False), hints=hints))(kappa)
    code, step = np.asarray(r.status.code), np.asarray(r.status.step)
    assert code[1] == NONFINITE and step[1] == 0
    assert np.all(np.delete(code, 1) == 0) and np.all(np.delete(step, 1) == -1)
    assert np.all(np.isfinite(np.asarray(r.ctrl_state.pieces[1])))  # the RBF weights  # the state is kept from before the step
    one = jf.simulate(CTRL, P0, W0, REF, n_steps=50, options=jf.SimOptions(record=False))
    np.testing.assert_array_equal(np.asarray(r.acc.sum_e2)[0], np.asarray(one.acc.sum_e2))


def test_non_hurwitz_gains_refused_unless_asked():
    bad = P0.replace(gains=P0.gains.replace(mu=-3.0))
    with pytest.raises(jf.ParameterError, match="Hurwitz"):
        jf.simulate(CTRL, bad, W0, REF, n_steps=N)
    r = jf.simulate(CTRL, bad, W0, REF, n_steps=N, allow_unstable=True)
    assert r.traj.F.shape == (N,)


def test_bad_step_count_and_noise_shape():
    with pytest.raises(jf.ParameterError, match="n_steps"):
        jf.simulate(CTRL, P0, W0, REF, n_steps=0)
    with pytest.raises(jf.ParameterError, match="duration"):
        jf.simulate(CTRL, P0, W0, REF, duration=-1.0)
    with pytest.raises(jf.ParameterError, match="noise"):
        jf.simulate(CTRL, P0, W0, REF, n_steps=10, noise=jnp.zeros(5))


def test_float32_runs():
    p32 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), P0)
    w32 = W0.replace(membrane=jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float32), W0.membrane))
    r = jf.simulate(CTRL, p32, w32, REF, n_steps=N, noise=jnp.zeros(N, jnp.float32))
    assert r.traj.F.dtype == jnp.float32
    r64 = jf.simulate(CTRL, P0, W0, REF, n_steps=N, noise=jnp.zeros(N))
    np.testing.assert_allclose(np.asarray(r.traj.F), np.asarray(r64.traj.F), atol=2e-4)


def test_rk4_matches_tight_reference_integration_with_replayed_inputs():
    """Ideal world, inputs replayed from a recorded run: the simulator's RK4 force at every
    sample agrees with scipy's solve_ivp (rtol 1e-10, max step Ts/5) to about 1e-7 N."""
    from scipy.integrate import solve_ivp

    from jaxforce.world import plant as P

    w = jf.world("ideal")
    n = 1000
    r = jf.simulate(CTRL, P0, w, REF, n_steps=n)
    u = np.asarray(jf.drive_output(r.traj.u_applied, w.plant.drive))
    p, mem = w.plant, w.membrane

    @jax.jit
    def deriv(y, uk):
        d = P.derivative(P.PlantState(y[0], y[1], y[2], 0.0 * y[0]), uk, p, mem)
        return jnp.stack([d.x, d.v, d.z_bw])

    def rhs(_, y, uk):
        return np.asarray(deriv(y, uk))

    y = np.zeros(3)
    F_ref = [0.0]
    Ts = w.Ts
    for k in range(n - 1):
        sol = solve_ivp(rhs, (0.0, Ts), y, args=(u[k],), method="DOP853", rtol=1e-10, atol=1e-14, max_step=Ts / 5)
        y = sol.y[:, -1]
        F_ref.append(float(jf.contact_force(y[0], y[1], mem)))
    err = np.max(np.abs(np.asarray(r.traj.F) - np.array(F_ref)))
    assert err < 2e-7, err


def test_missing_fast_loop_flag_warns_once(tmp_path):
    """A script that forgets jaxforce._xla.flags.apply() is told why its CPU runs are slow (once)."""
    import os
    import subprocess
    import sys

    code = (
        "import warnings, jaxforce as jf\n"
        "c = jf.controller('proposed')\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    for _ in range(2):\n"
        "        jf.simulate(c, c.default_params(), jf.world('ideal'), jf.sinusoid(1.0), n_steps=5)\n"
        "print(sum(issubclass(x.category, jf.xla_env.SlowCPULoopWarning) for x in w))\n"
    )
    base = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAXFORCE_FAST_CPU_LOOPS")}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    base["PYTHONPATH"] = root + os.pathsep + base.get("PYTHONPATH", "")
    run = lambda env, prefix="": subprocess.run([sys.executable, "-c", prefix + code], env=env, capture_output=True,
                                                text=True, check=True).stdout.split()[-1]
    assert run(base) == "1"
    assert run(base, "import jaxforce._xla.flags as e; e.apply()\n") == "0"
    assert run({**base, "JAXFORCE_FAST_CPU_LOOPS": "0"}) == "0"


@pytest.mark.parametrize("delay", [1, 2])
def test_run_continues_from_a_saved_loop_state(delay):
    # 0..T in one call equals 0..T/2, then T/2..T from its final LoopState (trajectory, accumulators,
    # status, diagnosis, final state), when both segments are told the whole run's horizon.
    from jaxforce.simulate import initial_state, merge_segments, restart_sums

    T, T1 = 400, 200
    w = W0.replace(delay=delay)
    key = jax.random.PRNGKey(7)
    full = _sim(world=w, key=key, n=T)
    a = _sim(world=w, key=key, n=T1, horizon=T)
    assert int(a.final.k) == T1
    b = _sim(world=w, key=key, n=T - T1, init=a.final)  # horizon defaults to init.k + n_steps = T
    assert int(b.final.k) == T
    joined = jax.tree_util.tree_map(lambda x, y: jnp.concatenate([x, y]), a.traj, b.traj)
    assert_tree_allclose(joined, full.traj, rtol=1e-12, atol=1e-15)
    assert_tree_allclose(b.acc, full.acc, rtol=1e-12, atol=1e-15)
    assert_tree_allclose((b.status, b.diagnosis, b.final), (full.status, full.diagnosis, full.final),
                         rtol=1e-12, atol=1e-15)
    # given noise is the whole run's, shape (horizon,)
    noise = jax.random.normal(key, (T,))
    c = _sim(world=w, n=T - T1, init=a.final, noise=noise)
    assert_tree_allclose(c.acc, full.acc, rtol=1e-12, atol=1e-15)
    # K segments from saved states (the first from initial_state), vmapped, each with its sums restarted:
    # merged, the whole run's accumulators
    K = 4
    W = T // K
    states = [initial_state(CTRL, P0, w)]
    for _ in range(1, K):
        states.append(_sim(world=w, key=key, n=W, init=states[-1], horizon=T).final)
    starts = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[restart_sums(s) for s in states])
    seg = jax.vmap(lambda st: _sim(world=w, key=key, n=W, init=st, horizon=T))(starts)
    assert_tree_allclose(merge_segments(starts, seg.acc), full.acc, rtol=1e-11, atol=1e-14)
    last = jax.tree_util.tree_map(lambda x: x[-1], (seg.status, seg.final._replace(acc=None)))
    assert_tree_allclose(last, (full.status, full.final._replace(acc=None)), rtol=1e-11, atol=1e-14)


def test_merged_segments_keep_the_time_of_the_first_largest_error():
    from jaxforce.simulate import initial_state, merge_segments

    acc = initial_state(CTRL, P0, W0).acc
    ends = jax.tree_util.tree_map(lambda a: jnp.stack([a] * 4), acc)._replace(
        max_abs_e=jnp.array([1.0, 3.0, 3.0, 2.0]), t_max_e=jnp.array([0.1, 0.2, 0.3, 0.4]))
    starts = initial_state(CTRL, P0, W0)
    starts = jax.tree_util.tree_map(lambda a: jnp.stack([a] * 4), starts)
    merged = merge_segments(starts, ends)
    assert float(merged.max_abs_e) == 3.0 and float(merged.t_max_e) == 0.2


def test_loop_state_errors():
    a = _sim(n=100, horizon=200)
    with pytest.raises(jf.ParameterError, match="runs past horizon"):
        _sim(n=150, init=a.final, horizon=200)
    with pytest.raises(jf.ParameterError, match="horizon .* is required"):
        jax.vmap(lambda k: _sim(n=10, init=a.final._replace(k=k)).acc.n)(jnp.arange(2, dtype=jnp.int32))
    with pytest.raises(jf.ParameterError, match="noise must have shape"):
        _sim(n=100, horizon=200, noise=jnp.zeros(100))
    with pytest.raises(jf.ParameterError, match="LoopState"):
        _sim(n=10, init=(1, 2))


def test_a_start_off_the_stage_is_refused_before_compiling():
    with pytest.raises(jf.ParameterError, match=r"x0 = 0.05 m is outside the stage travel \[-0.01, 0.01\] m"):
        jf.simulate(CTRL, P0, W0, jf.sinusoid(0.5), x0=0.05, duration=0.1)
    with pytest.raises(jf.ParameterError, match="x0"):
        jf.simulate(CTRL, P0, W0, jf.sinusoid(0.5), x0=float("nan"), duration=0.1)


def test_params_of_another_controller_are_refused_by_name():
    pid = jf.controller("pid_dob").default_params()
    with pytest.raises(jf.ParameterError, match=r"simulate: params are PIDDOBParams; controller 'proposed' takes"):
        jf.simulate(CTRL, pid, W0, jf.sinusoid(0.5), duration=0.1)
    with pytest.raises(jf.ParameterError, match=r"stability_report: params are PIDDOBParams"):
        jf.stability_report(CTRL, pid, W0)
