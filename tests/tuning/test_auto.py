"""``estimator = "auto"`` (tuning/auto.py): the choice from the start point's relative sensitivities, the
rough-objective recipe at equal simulations, and the pipeline that records it."""

import dataclasses
import math

import numpy as np
import pytest

from jaxforce import ParameterError
from tuning import auto
from tuning import config as tconfig
from tuning.config import OptimizerConfig
from tuning.objective import build_scenarios, make_objective
from tuning.optimize import Tuner

TINY = "tuning/configs/tiny.toml"


def test_choice_follows_the_threshold_and_keeps_the_simulations():
    cfg = OptimizerConfig(estimator="auto", iterations=40, guard=True, lr=0.07)
    calm = auto.choose(cfg, np.array([0.4, 0.6, 99.0]), batch=6)
    assert calm == dataclasses.replace(cfg, estimator="pathwise")  # every other setting the config's
    for s in (np.array([0.4, 101.0]), np.array([0.5, math.inf])):
        rough = auto.choose(cfg, s, batch=6)
        assert (rough.estimator, rough.samples, rough.guard, rough.guard_scale) == ("zero_order", 2, True, 8.0)
        assert rough.lr == 0.07 and rough.smoothing_start is None
        rough.check()
        # no more simulations than the config's 40 guarded pathwise steps, and less than one step fewer
        pw = 40 * calm.sims_per_step(6)
        assert pw - rough.sims_per_step(6) < rough.iterations * rough.sims_per_step(6) <= pw
    # a config's larger trust region is kept; without the guard the rough recipe turns it on, and one
    # step is the least it runs
    assert auto.choose(dataclasses.replace(cfg, guard_scale=20.0), np.array([1e3]), 6).guard_scale == 20.0
    tiny = auto.choose(OptimizerConfig(estimator="auto", iterations=1), np.array([1e3]), 6)
    assert tiny.guard and tiny.iterations == 1


def test_auto_counts_the_simulations_of_pathwise_and_is_resolved_before_a_tuner():
    cfg = OptimizerConfig()  # the default
    assert cfg.estimator == "auto" and cfg.sigma_start == 0.0 and not cfg.smooth
    assert cfg.sims_per_step(4) == dataclasses.replace(cfg, estimator="pathwise").sims_per_step(4)
    c = tconfig.load(TINY)
    rp = tconfig.build_reparam(c)
    ctrl, _ = tconfig.start_params(c)
    train, _ = build_scenarios(c.train)
    obj = make_objective(ctrl, rp, c.train, c.objective)
    tu = Tuner(obj, train, dataclasses.replace(c.optimizer, estimator="auto"), 0)  # resolves it
    assert tu.cfg == c.optimizer and tu.estimator_choice["estimator"] == "pathwise"
    assert Tuner(obj, train, c.optimizer, 0).estimator_choice is None
    same, ev = auto.resolve(c.optimizer, obj, train, rp.init(), c.batch_size())  # a concrete one: unchanged
    assert same is c.optimizer and ev is None
    from tuning import estimators
    with pytest.raises(ParameterError, match="'auto' must be resolved first"):
        estimators.runs_per_scenario(dataclasses.replace(c.optimizer, estimator="auto"))


def test_sensitivity_is_small_on_a_tracking_loop_and_large_on_an_oscillating_one():
    c = tconfig.load(TINY)
    ctrl, _ = tconfig.start_params(c)
    rp = tconfig.build_reparam(c)
    train, _ = build_scenarios(c.train)
    obj = make_objective(ctrl, rp, c.train, c.objective)
    opt = dataclasses.replace(c.optimizer, estimator="auto")
    z0 = rp.init()
    calm, ev = auto.resolve(opt, obj, train, z0, c.batch_size())
    assert calm.estimator == "pathwise" and ev["estimator"] == "pathwise" and ev["rough_scenarios"] == 0
    assert ev["sensitivity_max"] < 10 and ev["scenarios"] == train.size
    # mu x 8 (80): beyond the one-sample delay's limit (docs/tuning-defaults.md), the loop oscillates
    loud = {**z0, "gains.mu": z0["gains.mu"] + np.log(8.0)}
    s = auto.start_sensitivity(obj, train, loud, opt.boundary_start, forward=True)
    assert np.max(s) > auto.ROUGH_RATIO, s
    rough, ev = auto.resolve(opt, obj, train, loud, c.batch_size())
    assert rough.estimator == "zero_order" and ev["rough_scenarios"] >= 1 and ev["threshold"] == auto.ROUGH_RATIO
    # the gradient mode does not change the measure
    np.testing.assert_allclose(auto.start_sensitivity(obj, train, loud, opt.boundary_start, forward=False), s,
                               rtol=1e-6)



def test_a_rough_start_tunes_with_zero_order_and_resumes_exactly(tmp_path):
    """From a start whose loop oscillates, "auto" resolves to the rough recipe (the same way on resume), and
    a run stopped and resumed from its checkpoint is bit-identical to the uninterrupted one."""
    import jax

    from jaxforce.io import save_params
    from tuning.optimize import load_checkpoint

    from ..helpers import assert_tree_allclose

    base = tconfig.load(TINY)
    ctrl, p0 = tconfig.start_params(base)
    loud = tmp_path / "loud.json"
    save_params(loud, ctrl.name, p0.replace(gains=p0.gains.replace(mu=80.0)))
    c = tconfig.load(TINY, {"start_params": str(loud)})
    rp = tconfig.build_reparam(c)
    train, _ = build_scenarios(c.train)
    obj = make_objective(ctrl, rp, c.train, c.objective)
    opt = dataclasses.replace(c.optimizer, estimator="auto", iterations=40)  # 40 unguarded pathwise steps
    tu = Tuner(obj, train, opt, 0)
    assert tu.cfg.estimator == "zero_order" and tu.cfg.guard and tu.cfg.iterations == 5  # 160 // 32 sims
    z0 = rp.init()
    full = tu.run(tu.init(z0), progress=False)
    ck = tmp_path / "checkpoint.npz"
    tu.run(tu.init(z0), progress=False, checkpoint_path=ck, every=2, stop_after=3)
    again = Tuner(obj, train, opt, 0)  # a resumed process resolves again
    assert again.cfg == tu.cfg and again.estimator_choice == tu.estimator_choice
    done = again.run(load_checkpoint(ck, again, z0, fp=""), progress=False)
    assert_tree_allclose(done.z, full.z, rtol=0, atol=0)
    assert full.sims == 5 * tu.cfg.sims_per_step(train.size) <= 40 * opt.sims_per_step(train.size)
    assert not jax.tree_util.tree_all(jax.tree_util.tree_map(lambda a, b: bool(np.all(a == b)), full.z, z0))


def test_each_batched_problem_gets_the_choice_it_gets_alone():
    from tuning.batched import scenarios_for_membrane

    c = tconfig.load(TINY)
    ctrl, _ = tconfig.start_params(c)
    rp = tconfig.build_reparam(c)
    obj = make_objective(ctrl, rp, c.train, c.objective)
    opt = dataclasses.replace(c.optimizer, estimator="auto")
    # lightly damped tissue, and soft, highly damped tissue on which the default gains limit-cycle (the
    # robust problem's rough scenarios)
    mems = [(2e4, 1.5 * 10 * 2e4, 1.5), (1.12e4, 1.5 * 100 * 1.12e4, 1.86)]
    trains = [scenarios_for_membrane(c.train, *m) for m in mems]
    each = auto.resolve_each(opt, obj, trains, rp.init(), 4)
    alone = [auto.resolve(opt, obj, t, rp.init(), 4) for t in trains]
    assert [e[0].estimator for e in each] == ["pathwise", "zero_order"]
    for (c1, e1), (c2, e2) in zip(each, alone):
        assert c1 == c2 and e1["rough_scenarios"] == e2["rough_scenarios"]
        np.testing.assert_allclose(e1["sensitivity_max"], e2["sensitivity_max"], rtol=1e-9)


def test_the_cli_refuses_a_missing_config_in_one_line(tmp_path):
    from ..helpers import assert_module_refuses

    assert_module_refuses("tuning.auto", ["--config", TINY, tmp_path / "nope.toml"], ["nope.toml"])
