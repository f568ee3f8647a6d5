import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.world.contact import contact_stiffness, indentation_for_force


def test_no_contact_no_force():
    mem = jf.membrane()
    x = jnp.linspace(-1e-3, 0.0, 11)
    for v in (-0.1, 0.0, 0.1):
        assert np.all(np.asarray(jf.contact_force(x, v, mem)) == 0.0)


def test_force_never_negative():
    mem = jf.membrane("two_layer")
    rng = np.random.default_rng(0)
    x = rng.uniform(-1e-3, 2e-3, 2000)
    v = rng.uniform(-1.0, 1.0, 2000)  # includes fast retraction, where lambda + gamma v < 0
    F = np.asarray(jf.contact_force(x, v, mem))
    assert np.all(F >= 0.0)
    assert np.any(F == 0.0) and np.any(F > 0.0)


def test_single_layer_calibration():
    # spec: 0.2 N at about 0.45 mm with the single layer
    x = float(indentation_for_force(0.2, jf.membrane()))
    assert 0.44e-3 < x < 0.48e-3
    assert float(jf.contact_force(x, 0.0, jf.membrane())) == pytest.approx(0.2, rel=1e-12)


@pytest.mark.parametrize("x", [-1e-4, 0.0, 1e-9, 3e-4])
def test_safe_pow_gradients_finite(x):
    g = jax.grad(lambda x, p: jf.safe_pow(x, p), argnums=(0, 1))(x, 1.5)
    assert all(np.isfinite(np.asarray(v)) for v in g)
    gF = jax.grad(lambda x, v, lam, gam, nu: jf.contact_force(x, v, jf.Membrane(lam, gam, nu)), argnums=(0, 1, 2, 3, 4))(
        x, 1e-3, 2e4, 6e5, 1.5
    )
    assert all(np.isfinite(np.asarray(v)) for v in gF)


def test_stiffness_matches_derivative():
    mem = jf.membrane()
    x = 3e-4
    k_ad = jax.grad(lambda x: jf.contact_force(x, 0.0, mem))(x)
    np.testing.assert_allclose(k_ad, contact_stiffness(x, mem), rtol=1e-12)


@pytest.mark.parametrize(
    "field,value",
    [("lam", 0.0), ("lam", -1.0), ("gamma", -1.0), ("nu", 0.0), ("nu", -1.5), ("nu", float("nan"))],
)
def test_bad_membrane_rejected(field, value):
    with pytest.raises(jf.ParameterError, match=f"Membrane.{field}"):
        jf.Membrane(**{field: value})


def test_unknown_membrane_preset():
    with pytest.raises(jf.ParameterError, match="single_layer"):
        jf.membrane("three_layer")
