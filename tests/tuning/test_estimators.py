"""The gradient estimators (tuning/estimators.py) on closed-form problems: unbiased on a smooth problem, the
smoothed derivative on a non-smooth toy, exact resume, NaN gradients never reach z or a checkpoint."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import norm

from jaxforce import ParameterError
from tuning import estimators
from tuning.config import CONCRETE_ESTIMATORS, OptimizerConfig
from tuning.optimize import Tuner, load_checkpoint

from ..helpers import assert_tree_allclose
from .fakes import Fake, scenarios


def _cfg(estimator, **kw):
    base = dict(estimator=estimator, samples=4 if estimator != "alpha_order" else 4, iterations=4, lr=0.05,
                eval_every=0, resample_noise=True)
    if estimator != "pathwise":
        base.update(smoothing_start=0.05, smoothing_end=0.05)
    base.update(kw)
    cfg = OptimizerConfig(**base)
    cfg.check()
    return cfg


def _draws(cfg, obj, z, sc, reps, sigma):
    """``reps`` independent estimates (one per key) of the batch gradient, flattened: ``(reps, d)``."""
    def one(key):
        dz = estimators.offsets(cfg, key, z, sc.size, sigma) if cfg.smooth else None
        _, _, g, info = estimators.estimate(cfg, obj, z, sc, 0.0, dz, jnp.asarray(sigma), False)
        return jnp.concatenate([jnp.ravel(g[k]) for k in sorted(g)]), info

    return jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(1), reps))


@pytest.mark.parametrize("name", CONCRETE_ESTIMATORS)
def test_estimators_unbiased_on_a_smooth_problem(name):
    # l_i = weighted quadratic + a small sinusoid: with sigma = 0.05 the smoothed gradient differs from the
    # exact one by amp (1 - exp(-sigma^2 / 2)) ~ 6e-5, far below the standard errors here.
    obj = Fake(amp=0.05)
    sc = scenarios(6, 3)
    z = {"a": jnp.asarray(0.2), "b": jnp.asarray([-0.3, 0.6])}
    exact = jax.grad(lambda z_: obj.loss(z_, sc, 0.0)[0])(z)
    exact = np.concatenate([np.ravel(exact[k]) for k in sorted(exact)])
    cfg = _cfg(name, trim_factor=50.0)
    g, _ = _draws(cfg, obj, z, sc, 400, 0.05)
    g = np.asarray(g)
    mean, se = g.mean(0), g.std(0, ddof=1) / math.sqrt(g.shape[0])
    assert np.all(np.abs(mean - exact) <= 4 * se + 1e-9 * np.abs(exact) + 1e-12), (name, mean, exact, se)
    if name == "pathwise":
        np.testing.assert_allclose(g[0], exact, rtol=1e-12)


@pytest.mark.parametrize("forward", [False, True])
@pytest.mark.parametrize("name", CONCRETE_ESTIMATORS)
def test_every_estimator_adds_the_barrier_at_z(name, forward):
    # The objective's certificate barrier is part of the loss every estimator descends and the guard compares:
    # with the same offsets, switching it on adds exactly its value at z and its gradient (not smoothed).
    sc = scenarios(6, 3)
    z = {"a": jnp.asarray(0.2), "b": jnp.asarray([-0.3, 0.6])}
    cfg = _cfg(name)
    on, off = Fake(w_radius=2.0), Fake()
    sigma = jnp.asarray(0.05)
    dz = estimators.offsets(cfg, jax.random.PRNGKey(3), z, sc.size, 0.05) if cfg.smooth else None
    l1, _, g1, _ = estimators.estimate(cfg, on, z, sc, 0.0, dz, sigma, forward)
    l0, _, g0, _ = estimators.estimate(cfg, off, z, sc, 0.0, dz, sigma, forward)
    bar = lambda y: on.barrier(y, sc)
    assert float(bar(z)) > 0.1
    np.testing.assert_allclose(float(l1 - l0), float(bar(z)), rtol=1e-12)
    assert_tree_allclose(jax.tree_util.tree_map(lambda a, b: a - b, g1, g0), jax.grad(bar)(z), rtol=1e-10, atol=1e-12)
    c1 = estimators.candidate_loss(cfg, on, z, sc, 0.0, dz)
    c0 = estimators.candidate_loss(cfg, off, z, sc, 0.0, dz)
    np.testing.assert_allclose(float(c1 - c0), float(bar(z)), rtol=1e-12)


@pytest.mark.parametrize("name", ["zero_order", "alpha_order"])
def test_zero_order_and_blend_converge_to_the_smoothed_derivative_of_a_step(name):
    # l(z) = H(z): the pathwise derivative is 0 everywhere; the Gaussian-smoothed objective is Phi(z / sigma),
    # its derivative the density phi(z / sigma) / sigma. The alpha-order blend sees g1 = 0 with zero variance
    # (alpha* = 1) far outside the zero-order confidence interval and falls back to zero order.
    obj = Fake(kind="step")
    sigma, z0 = 0.3, 0.1
    sc = scenarios(32, 1)
    z = {"x": jnp.asarray(z0)}
    want = norm.pdf(z0 / sigma) / sigma
    cfg = _cfg(name, samples=16, smoothing_start=sigma, smoothing_end=sigma)
    g, info = _draws(cfg, obj, z, sc, 64, sigma)
    g = np.asarray(g)[:, 0]
    mean, se = g.mean(), g.std(ddof=1) / math.sqrt(g.size)
    assert abs(mean - want) <= 4 * se, (mean, want, se)
    assert se < 0.02 * want  # converged: the estimate is within a few per cent
    if name == "alpha_order":
        assert float(jnp.mean(info["fallback"])) > 0.5
    pathwise = jax.grad(lambda z_: obj.loss(z_, sc, 0.0)[0])(z)["x"]
    assert float(pathwise) == 0.0


def _tuner(name, obj, sc, **kw):
    cfg = _cfg(name, iterations=5, guard=True, **kw)
    return Tuner(obj, sc, cfg, seed=3)


@pytest.mark.parametrize("guard_scale", [1.0, 4.0])
@pytest.mark.parametrize("name", CONCRETE_ESTIMATORS)
def test_resume_is_exact_for_every_estimator(name, guard_scale, tmp_path):
    obj, sc = Fake(), scenarios(4, 3)
    z0 = {"a": jnp.asarray(0.0), "b": jnp.asarray([0.0, 0.0])}
    tu = _tuner(name, obj, sc, batch_size=3, guard_scale=guard_scale)
    full = _assert_resume_exact(tu, z0, tmp_path / "checkpoint.npz")
    assert full.sims == 5 * tu.cfg.sims_per_step(3)


def _assert_resume_exact(tu, z0, ck):
    """Run ``tu`` whole, then stopped after 3 steps (checkpoint every 2) and resumed: bit-identical; the whole run."""
    full = tu.run(tu.init(z0), progress=False)
    part = tu.run(tu.init(z0), progress=False, checkpoint_path=ck, every=2, stop_after=3)
    assert part.iteration == 3
    resumed = load_checkpoint(ck, tu, z0, fp="")
    assert resumed.iteration == 2
    done = tu.run(resumed, progress=False)
    assert_tree_allclose(done.z, full.z, rtol=0, atol=0)
    assert_tree_allclose(done.opt_state, full.opt_state, rtol=0, atol=0)
    strip = lambda h: [{k: v for k, v in r.items() if k != "wall_s"} for r in h]
    assert strip(done.history) == strip(full.history)
    return full


@pytest.mark.parametrize("name", CONCRETE_ESTIMATORS)
def test_nan_gradients_never_reach_z_or_a_checkpoint(name, tmp_path):
    # a NaN derivative with finite losses (zero_order differentiates nothing: a NaN loss there)
    obj = Fake(nan_grad=name != "zero_order", nan_value=name == "zero_order")
    sc = scenarios(4, 3)
    z0 = {"a": jnp.asarray(0.0), "b": jnp.asarray([0.0, 0.0])}
    tu = _tuner(name, obj, sc)
    ck = tmp_path / "checkpoint.npz"
    st = tu.run(tu.init(z0), progress=False, checkpoint_path=ck, every=1)
    assert st.n_skipped == 5 and all(r["skipped"] for r in st.history)
    assert_tree_allclose(st.z, z0, rtol=0, atol=0)
    back = load_checkpoint(ck, tu, z0, fp="")
    leaves = jax.tree_util.tree_leaves((back.z, back.best_z, back.opt_state))
    assert all(np.all(np.isfinite(np.asarray(v))) for v in leaves)
    assert all(r["grad_norm_total"] is None and all(v is None for v in r["grad_norm"].values()) for r in back.history)


def test_estimator_config_errors():
    with pytest.raises(ParameterError, match=r"optimizer.estimator = 'nope'.*allowed: \['auto', 'pathwise', 'smoothing'"):
        OptimizerConfig(estimator="nope").check()
    with pytest.raises(ParameterError, match="samples"):
        OptimizerConfig(estimator="alpha_order", samples=1).check()
    with pytest.raises(ParameterError, match="smoothing_start"):
        OptimizerConfig(estimator="smoothing", smoothing_start=0.0).check()
    # unset smoothing: 0 for pathwise, 0.3 -> 0.05 for the sampling estimators
    assert OptimizerConfig().sigma_start == 0.0 and not OptimizerConfig().smooth
    c = OptimizerConfig(estimator="alpha_order", samples=3, guard=True)
    assert (c.sigma_start, c.sigma_end) == (0.3, 0.05) and c.sims_per_step(10) == 10 * 6 * 2
    assert dataclasses.replace(c, estimator="smoothing").sims_per_step(10) == 10 * 3 * 2


# -- windowed (multiple-shooting) gradients on the simulator ------------------------------------------
GAINS = ["gains.mu", "gains.alpha", "gains.beta", "rbf.kappa", "smc.rho", "smc.theta"]


@pytest.fixture(scope="module")
def small():
    """Two scenarios of 0.2 s (200 control steps), the six gains: objective, scenarios, start z."""
    from tuning import config as tconfig
    from tuning.objective import build_scenarios, make_objective

    cfg = tconfig.from_dict({
        "tune": {"params": GAINS},
        "train": {"freqs": [0.5, 1.0], "duration": 0.2, "seeds": [0]},
        "heldout": {"freqs": [1.0], "duration": 0.2, "membranes": ["two_layer"], "n_sampled": 0, "seeds": [100]},
        "optimizer": {"estimator": "windowed", "windows": 4, "iterations": 4, "lr": 0.1, "eval_every": 0,
                      "guard": True},
        "baseline": {"method": "none"},
    })
    ctrl, _ = tconfig.start_params(cfg)
    rp = tconfig.build_reparam(cfg)
    obj = make_objective(ctrl, rp, cfg.train, cfg.objective)
    sc, _ = build_scenarios(cfg.train)
    z = {k: jnp.asarray(v) for k, v in rp.init().items()}
    return cfg, obj, sc, z


def _flat(g):
    return np.concatenate([np.ravel(np.asarray(g[k])) for k in sorted(g)])


def test_windowed_with_one_window_is_pathwise(small):
    cfg, obj, sc, z = small
    b = jnp.asarray(cfg.optimizer.boundary_start)
    one = dataclasses.replace(cfg.optimizer, windows=1)
    lw, _, gw, _ = jax.jit(lambda z_: estimators.estimate(one, obj, z_, sc, b, None, 0.0, True))(z)
    pw = dataclasses.replace(cfg.optimizer, estimator="pathwise")
    lp, _, gp, _ = jax.jit(lambda z_: estimators.estimate(pw, obj, z_, sc, b, None, 0.0, True))(z)
    assert float(lw) == pytest.approx(float(lp), rel=1e-12)
    np.testing.assert_allclose(_flat(gw), _flat(gp), rtol=1e-9, atol=1e-12 * np.abs(_flat(gp)).max())
    assert estimators.runs_per_scenario(one) == 1 and estimators.runs_per_scenario(cfg.optimizer) == 2


def test_windowed_is_the_gradient_of_the_windowed_objective(small):
    # The estimate equals jax.grad of the windowed objective written out here with jaxforce.simulate alone:
    # the window starts from one run at z split into K segments, held fixed; per scenario RMSE from the
    # windows' summed squared errors, MaxAE the max of their maxima; the value is the full objective's.
    import jaxforce as jf
    from jaxforce.simulate import restart_sums
    from tuning.objective import MN, scenario_world

    cfg, obj, sc, z = small
    K, n = cfg.optimizer.windows, obj.n_steps
    W = n // K
    b = jnp.asarray(cfg.optimizer.boundary_start)
    loss, per, g, _ = jax.jit(lambda z_: estimators.estimate(cfg.optimizer, obj, z_, sc, b, None, 0.0, True))(z)
    full, per_full = obj.loss(z, sc, b)
    assert float(loss) == pytest.approx(float(full), rel=1e-10)
    np.testing.assert_allclose(np.asarray(per.rmse), np.asarray(per_full.rmse), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(per.maxae), np.asarray(per_full.maxae), rtol=1e-12)

    def scen(i):
        s = sc.take(i)
        world = scenario_world(obj.world, s)
        ref = jf.sinusoid(1.0).replace(freq=s.freq)
        noise = jax.random.normal(s.key, (n,))
        return world, ref, noise

    def run(params, i, init, steps):
        world, ref, noise = scen(i)
        return jf.simulate(obj.controller, params, world, ref, n_steps=steps, init=init, horizon=n, noise=noise,
                           options=jf.SimOptions(record=False), allow_unstable=True)

    p0 = obj.params_at(z, b)
    starts = []
    for i in range(sc.size):  # entry 0: the run starts at rest (no init)
        st, r = [None], None
        for _ in range(1, K):
            r = run(p0, i, None if r is None else r.final, W)
            st.append(jax.lax.stop_gradient(r.final))
        starts.append(st)

    def windowed(z_):
        params = obj.params_at(z_, b)
        c0 = obj.controller.init(params)  # the parameter-derived controller constants (P, PB) follow z in every window
        follow = lambda st: st._replace(ctrl=jax.tree_util.tree_map(lambda c, i: c + i - jax.lax.stop_gradient(i),
                                                                    st.ctrl, c0))
        Js = []
        for i in range(sc.size):
            accs = [run(params, i, None if j == 0 else restart_sums(follow(starts[i][j])), W).acc for j in range(K)]
            n_j = [accs[0].n] + [a.n - starts[i][j].acc.n for j, a in enumerate(accs) if j > 0]
            rmse = jnp.sqrt(sum(a.sum_e2 for a in accs) / sum(n_j))
            maxae = jnp.max(jnp.stack([a.max_abs_e for a in accs]))
            Js.append(MN * (rmse + maxae))
        return jnp.mean(jnp.stack(Js))

    assert float(windowed(z)) == pytest.approx(float(full), rel=1e-10)
    want = jax.grad(windowed)(z)
    np.testing.assert_allclose(_flat(g), _flat(want), rtol=1e-7, atol=1e-10 * np.abs(_flat(want)).max())
    # the bias is real: the cross-window terms are missing from the estimate
    pw = dataclasses.replace(cfg.optimizer, estimator="pathwise")
    gp = jax.jit(lambda z_: estimators.estimate(pw, obj, z_, sc, b, None, 0.0, True))(z)[2]
    assert not np.allclose(_flat(g), _flat(gp), rtol=1e-3)


def test_windowed_resume_is_exact_on_the_simulator(small, tmp_path):
    cfg, obj, sc, z = small
    tu = Tuner(obj, sc, cfg.optimizer, seed=0)
    full = _assert_resume_exact(tu, z, tmp_path / "checkpoint.npz")
    assert full.n_skipped == 0
    assert full.sims == 4 * (2 + 1) * sc.size  # 4 steps x (warm start + windows + the guard's forward run)
    assert tu.n_traces == 1


def test_windowed_config_errors():
    from tuning import config as tconfig

    with pytest.raises(ParameterError, match=r"optimizer.windows = 0 must be an integer in \[1, "):
        OptimizerConfig(estimator="windowed", windows=0).check()
    with pytest.raises(ParameterError, match=r"optimizer.windows = 3 does not cut .* 200 control steps.*"
                                             r"allowed: a divisor of 200: \[1, 2, 4, 5, 8, 10"):
        tconfig.from_dict({"train": {"duration": 0.2}, "baseline": {"method": "none"},
                           "optimizer": {"estimator": "windowed", "windows": 3}})
    c = OptimizerConfig(estimator="windowed", guard=True)
    c.check()
    assert (c.sigma_start, c.sigma_end, c.smooth, c.n_samples) == (0.0, 0.0, False, 1)
    assert c.sims_per_step(10) == 10 * (2 + 1)  # the guard re-runs the full objective once


def test_trust_region_starts_at_guard_scale_and_shrinks_and_grows_within_it():
    obj, sc = Fake(amp=0.0), scenarios(4, 3, spread=0.0)  # minimum at x = 1
    z0 = {"a": jnp.asarray(-3.0), "b": jnp.asarray([-3.0, -3.0])}
    one = Tuner(obj, sc, _cfg("pathwise", iterations=1, schedule="constant", guard=True), seed=0)
    four = Tuner(obj, sc, _cfg("pathwise", iterations=1, schedule="constant", guard=True, guard_scale=4.0), seed=0)
    s1, s4 = one.run(one.init(z0), progress=False), four.run(four.init(z0), progress=False)
    assert s1.history[0]["accepted"] and s4.history[0]["accepted"]
    assert s4.history[0]["step_scale"] == 4.0 and s1.history[0]["step_scale"] == 1.0
    # the first step is guard_scale x Adam's update (the same gradient and Adam state)
    for k in z0:
        np.testing.assert_allclose(np.asarray(s4.z[k] - z0[k]), 4.0 * np.asarray(s1.z[k] - z0[k]), rtol=1e-12)
    # a step far too long for the bowl: rejected, the scale halves; accepted ones grow it back, capped at 8
    G = 8.0
    tu = Tuner(obj, sc, _cfg("pathwise", iterations=12, lr=2.0, schedule="constant", guard=True, guard_scale=G),
               seed=0)
    st = tu.run(tu.init(z0), progress=False)
    h = st.history
    assert h[0]["step_scale"] == G and not h[0]["accepted"]
    for a, b in zip(h, h[1:]):
        want = min(G, a["step_scale"] * 1.5) if a["accepted"] else a["step_scale"] * 0.5
        assert b["step_scale"] == pytest.approx(want)
    assert max(r["step_scale"] for r in h) <= G and any(r["accepted"] for r in h)
    assert st.best_loss < h[0]["loss"]


def test_guard_scale_of_one_keeps_the_run_fingerprint():
    from tuning.optimize import fingerprint

    cfg = {"optimizer": dataclasses.asdict(OptimizerConfig()), "seed": 0}
    old = {"optimizer": {k: v for k, v in cfg["optimizer"].items() if k != "guard_scale"}, "seed": 0}
    assert fingerprint(cfg) == fingerprint(old)  # run folders made before the field still resume
    cfg["optimizer"]["guard_scale"] = 4.0
    assert fingerprint(cfg) != fingerprint(old)


@pytest.mark.parametrize("estimator", ["pathwise", "zero_order"])
def test_baseline_stream_draws_what_each_tuner_step_draws(estimator):
    # pycma's generation g and the gradient tuner's step g see the same scenarios and noise keys
    obj, sc = Fake(), scenarios(6, 3)
    tu = Tuner(obj, sc, _cfg(estimator, iterations=4, batch_size=3), seed=5)
    z0 = {"a": jnp.asarray(0.0), "b": jnp.asarray([0.0, 0.0])}
    st, stream = tu.init(z0), tu.batch_stream()
    seen = []
    for g in range(4):
        args, key, _ = tu.inputs(st)
        drawn = stream(g)
        for a, b in zip(args[2], drawn):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        seen.append(np.asarray(drawn.seed).tolist())
        st = st._replace(key=key)
    assert len({tuple(s) for s in seen}) > 1  # the minibatches do change between steps
