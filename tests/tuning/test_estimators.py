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
from tuning.config import ESTIMATORS, OptimizerConfig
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


@pytest.mark.parametrize("name", ESTIMATORS)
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


@pytest.mark.parametrize("name", ESTIMATORS)
def test_resume_is_exact_for_every_estimator(name, tmp_path):
    obj, sc = Fake(), scenarios(4, 3)
    z0 = {"a": jnp.asarray(0.0), "b": jnp.asarray([0.0, 0.0])}
    tu = _tuner(name, obj, sc, batch_size=3)
    full = tu.run(tu.init(z0), progress=False)
    ck = tmp_path / "checkpoint.npz"
    tu.run(tu.init(z0), progress=False, checkpoint_path=ck, every=2, stop_after=3)
    resumed = load_checkpoint(ck, tu, z0, fp="")
    assert resumed.iteration == 2
    done = tu.run(resumed, progress=False)
    assert_tree_allclose(done.z, full.z, rtol=0, atol=0)
    assert_tree_allclose(done.opt_state, full.opt_state, rtol=0, atol=0)
    strip = lambda h: [{k: v for k, v in r.items() if k != "wall_s"} for r in h]
    assert strip(done.history) == strip(full.history)
    assert full.sims == 5 * tu.cfg.sims_per_step(3)


@pytest.mark.parametrize("name", ESTIMATORS)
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
    with pytest.raises(ParameterError, match=r"optimizer.estimator = 'nope'.*allowed: \['pathwise', 'smoothing'"):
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
