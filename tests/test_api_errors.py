"""Bad input to the Python API is one ParameterError naming the argument, what it got and what is allowed,
raised before anything compiles; good input still composes with jit, vmap and grad."""

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf

SIM = sys.modules["jaxforce.simulate"]  # the module (jf.simulate is the function)
CTRL = jf.controller("proposed")
P0 = CTRL.default_params()
W0 = jf.world("default", "single_layer")
REF = jf.sinusoid(0.5)
KEY = jax.random.PRNGKey(0)
T = 0.05  # s: 50 steps, enough for every check
OPTS = jf.SimOptions(record=False)


def refused(match, fn, *args, **kw):
    """``fn(*args, **kw)`` raises a one-line ParameterError matching ``match``, and nothing was compiled."""
    before = SIM._simulate._cache_size()
    with pytest.raises(jf.ParameterError, match=match) as err:
        fn(*args, **kw)
    assert "\n" not in str(err.value)
    assert SIM._simulate._cache_size() == before
    return str(err.value)


def sim(*args, **kw):
    return jf.simulate(*args, **{"duration": T, "options": OPTS, **kw})


def test_controller_given_as_a_name():
    msg = refused(r"controller: got the str 'proposed'; allowed: a Controller object",
                  sim, "proposed", P0, W0, REF, KEY)
    assert "jaxforce.controller('proposed')" in msg


def test_world_and_reference_of_the_wrong_kind():
    refused(r"world: got the str 'default'; allowed: a jaxforce\.World", sim, CTRL, P0, "default", REF, KEY)
    refused(r"reference: got the float 0\.5; allowed: a jaxforce\.Reference", sim, CTRL, P0, W0, 0.5, KEY)
    refused(r"options: got a dict; allowed: a jaxforce\.SimOptions", sim, CTRL, P0, W0, REF, KEY, options={})


def test_duration_must_be_a_static_number():
    refused(r"duration: got the str '5'; allowed: a static Python number", jf.simulate, CTRL, P0, W0, REF, KEY,
            duration="5")


def test_traced_duration_or_n_steps_is_refused_with_the_reason():
    run_d = jax.jit(lambda d: sim(CTRL, P0, W0, REF, KEY, duration=d).acc.sum_e2)
    refused(r"duration: got a traced float64\[\].*allowed: a static Python number.*scan length", run_d, T)
    run_n = jax.jit(lambda n: sim(CTRL, P0, W0, REF, KEY, n_steps=n).acc.sum_e2)
    refused(r"n_steps: got a traced int64\[\].*allowed: a static Python int.*scan length", run_n, 50)
    # static, they are fine under jit
    ok = jax.jit(lambda mu: sim(CTRL, P0.replace(gains=P0.gains.replace(mu=mu)), W0, REF, KEY).acc.sum_e2)
    assert np.isfinite(float(ok(10.0)))


def test_an_int_key_is_a_seed():
    seeded = sim(CTRL, P0, W0, REF, 3)
    keyed = sim(CTRL, P0, W0, REF, jax.random.PRNGKey(3))
    np.testing.assert_array_equal(seeded.acc.sum_e2, keyed.acc.sum_e2)
    typed = sim(CTRL, P0, W0, REF, jax.random.key(3))
    np.testing.assert_array_equal(typed.acc.sum_e2, keyed.acc.sum_e2)
    # seeds may be traced: vmap over seeds equals the keys one by one
    by_seed = jax.vmap(lambda s: sim(CTRL, P0, W0, REF, s).acc.sum_e2)(jnp.arange(2))
    np.testing.assert_allclose(by_seed[1], sim(CTRL, P0, W0, REF, 1).acc.sum_e2, rtol=1e-12)
    refused(r"key: got the str '0'; allowed: a PRNG key", sim, CTRL, P0, W0, REF, "0")
    refused(r"key: got a float64 array of shape \(2,\); allowed: a PRNG key", sim, CTRL, P0, W0, REF, jnp.zeros(2))


def test_x0_of_the_wrong_shape():
    refused(r"x0: got a float64 array of shape \(3,\); allowed: a number", sim, CTRL, P0, W0, REF, KEY,
            x0=jnp.zeros(3))


def test_params_leaf_of_the_wrong_shape_names_its_path():
    bad = P0.replace(gains=P0.gains.replace(mu=jnp.ones(3)))
    refused(r"params\.gains\.mu: got shape \(3,\); allowed: shape \(\)", sim, CTRL, bad, W0, REF, KEY)
    bad = P0.replace(rbf=P0.rbf.replace(scale=np.ones(4)))
    refused(r"params\.rbf\.scale: got shape \(4,\); allowed: shape \(3,\)", sim, CTRL, bad, W0, REF, KEY)
    bad = P0.replace(gains=P0.gains.replace(alpha="1"))
    refused(r"params\.gains\.alpha: got the str '1'; allowed: a number", sim, CTRL, bad, W0, REF, KEY)
    bad = W0.replace(membrane=W0.membrane.replace(lam=jnp.ones(2) * 2e4))
    refused(r"world\.membrane\.lam: got shape \(2,\); allowed: shape \(\)", sim, CTRL, P0, bad, REF, KEY)


def test_the_number_of_rbf_centres_may_vary():
    c = jf.grid_centres((2, 2, 2))
    p = P0.replace(rbf=P0.rbf.replace(centres=c, widths=np.ones(len(c))))
    assert np.isfinite(float(sim(CTRL, p, W0, REF, KEY).acc.sum_e2))


def test_stability_report_refuses_forces_loop_radius_refuses():
    with pytest.raises(jf.ParameterError, match=r"F0 = -0\.1 is outside the allowed range \(0, 10\]"):
        jf.loop_radius(CTRL, P0, W0, -0.1)
    with pytest.raises(jf.ParameterError, match=r"loop_radii\.forces = .* is outside the allowed range \(0, 10\]"):
        jf.loop_radii(CTRL, P0, W0, np.array([0.1, 0.0]))
    refused(r"forces\[0\] = -0\.1 is outside the allowed range \(0, 10\]", jf.stability_report, CTRL, P0, W0,
            forces=(-0.1, 0.0))
    refused(r"forces\[1\] = 0 is outside the allowed range \(0, 10\]", jf.stability_report, CTRL, P0, W0,
            forces=(0.1, 0.0))
    refused(r"forces\[0\] = nan is not finite", jf.stability_report, CTRL, P0, W0, forces=(float("nan"),))
    refused(r"forces: got the float 0\.1; allowed: a sequence of operating forces", jf.stability_report, CTRL, P0,
            W0, forces=0.1)
    refused(r"controller: got the str 'proposed'", jf.stability_report, "proposed", P0, W0, forces=(0.1,))


def test_readme_composition_still_works():
    """vmap over a membrane parameter, grad with respect to a gain, jit: as in the README, checks in place."""
    def rmse(mu, lam):
        p = P0.replace(gains=P0.gains.replace(mu=mu))
        w = W0.replace(membrane=W0.membrane.replace(lam=lam))
        return jf.metrics(jf.simulate(CTRL, p, w, REF, duration=T, options=OPTS)).rmse

    lams = jnp.array([1e4, 2e4, 5e4])
    batched = jax.vmap(rmse, in_axes=(None, 0))(10.0, lams)
    one_by_one = [rmse(10.0, lam) for lam in lams]
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-10)
    from jaxforce.batch import vmap_runs

    np.testing.assert_allclose(vmap_runs(lambda lam: rmse(10.0, lam))(lams), one_by_one, rtol=1e-10)
    g = jax.grad(rmse)(10.0, W0.membrane.lam)
    assert np.isfinite(float(g))
    fd = (rmse(10.0 + 1e-4, W0.membrane.lam) - rmse(10.0 - 1e-4, W0.membrane.lam)) / 2e-4
    np.testing.assert_allclose(g, fd, rtol=1e-3)
    np.testing.assert_allclose(jax.jit(rmse)(10.0, 2e4), rmse(10.0, 2e4), rtol=1e-10)
    np.testing.assert_allclose(jax.jit(jax.grad(rmse))(10.0, 2e4), jax.grad(rmse)(10.0, 2e4), rtol=1e-10)


def test_a_parameter_file_of_a_dict_tree_is_refused_with_the_reason(tmp_path):
    # save_params used to fail with "ArrayImpl is not JSON serializable" (arrays) or write a file that no
    # loader could read back (floats); files, sweeps and export read dataclass fields by name
    with pytest.raises(jf.ParameterError, match="allowed: the controller's parameter dataclass"):
        jf.io.save_params(tmp_path / "p.json", "mine", {"kp": jnp.asarray(20.0)})
    assert not (tmp_path / "p.json").exists()
