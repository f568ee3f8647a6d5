"""Tests of jaxforce.paths: listing, reading, setting and resolving dotted paths in parameter pytrees."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.paths import get_path, leaf_paths, resolve_path, set_paths


def _params():
    return jf.controller("proposed").default_params()


def test_leaf_paths_lists_data_leaves_only():
    w = jf.world()
    paths = leaf_paths(w)
    assert "membrane.nu" in paths and "plant.friction.F_c" in paths
    assert "Ts" not in paths and "plant.friction.model" not in paths  # static fields are structure
    p = _params()
    assert "rbf.centres" in leaf_paths(p) and "rbf.centres" not in leaf_paths(p, scalars_only=True)
    assert list(leaf_paths(p, "params.", scalars_only=True))[0] == "params.b_hat"
    assert leaf_paths(w)["membrane.lam"] == w.membrane.lam


def test_get_and_set_paths_are_functional():
    p = _params()
    q = set_paths(p, {"gains.mu": 3.0, "gains.beta": 7.0, "b_hat": 0.3})
    assert (get_path(q, "gains.mu"), get_path(q, "gains.beta"), q.b_hat) == (3.0, 7.0, 0.3)
    assert get_path(q, "gains.alpha") == p.gains.alpha
    assert p.gains.mu == 10.0  # the input is unchanged
    assert set_paths(p, {}) is p
    with pytest.raises(jf.ParameterError, match="not a path"):
        get_path(p, "gains.nope")


def test_set_paths_works_under_jit_and_grad():
    p = jax.tree_util.tree_map(jnp.asarray, _params())
    f = lambda mu: get_path(set_paths(p, {"gains.mu": mu * 2.0}), "gains.mu") ** 2
    assert jax.jit(f)(1.5) == pytest.approx(9.0)
    assert jax.grad(f)(1.5) == pytest.approx(12.0)


def test_resolve_path_names_the_problem():
    p, w = _params(), jf.world()
    assert resolve_path(p, "kappa") == "rbf.kappa"  # a unique suffix (the tuner's short names)
    assert resolve_path(p, "gains.mu", short=False) == "gains.mu"
    with pytest.raises(jf.ParameterError, match=r"tune: unknown parameter 'kapa'.*allowed: \[.*'rbf.kappa'"):
        resolve_path(p, "kapa", where="tune")
    with pytest.raises(jf.ParameterError, match="unknown parameter 'kappa'"):
        resolve_path(p, "kappa", short=False)
    with pytest.raises(jf.ParameterError, match="structure"):
        resolve_path(w, "plant.friction.model")
    with pytest.raises(jf.ParameterError, match="is a group of parameters"):
        resolve_path(w, "membrane")
    with pytest.raises(jf.ParameterError, match="only scalar fields"):
        resolve_path(p, "rbf.centres", scalar=True)
    with pytest.raises(jf.ParameterError, match="'membrane.nu' is a value, not a group"):
        resolve_path(w, "membrane.nu.x")
    # A suffix shared by two leaves is ambiguous (World has plant.drive.u_max only once, but 'gamma' twice).
    with pytest.raises(jf.ParameterError, match="ambiguous"):
        resolve_path(w, "gamma")
    np.testing.assert_equal(resolve_path(w, "lam"), "membrane.lam")
