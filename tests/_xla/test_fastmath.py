"""The vectorisable float64 log and power of jaxforce._xla.fastmath."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxforce._xla.fastmath import log_positive, pow_positive


def _ulp_error(got, want):
    return np.abs(got - want) / np.spacing(np.abs(want))


def test_log_within_3_ulp_over_the_whole_positive_range():
    rng = np.random.default_rng(0)
    x = np.concatenate([
        np.exp(rng.uniform(np.log(1e-300), np.log(1.7e308), 200_000)),  # every binade
        rng.uniform(0.5, 2.0, 100_000),  # around 1, where log is small
        1.0 + np.spacing(1.0) * np.arange(1, 1000),  # just above 1
        [np.sqrt(0.5), np.nextafter(np.sqrt(0.5), 1), np.sqrt(2.0), np.nextafter(np.sqrt(2.0), 2)],
        [2.0**-1022, np.finfo(np.float64).max],
    ])
    got = np.asarray(jax.jit(log_positive)(jnp.asarray(x)))
    want = np.log(x)
    far = np.abs(want) > 1e-3
    assert _ulp_error(got[far], want[far]).max() <= 3.0
    # near 1 the error is absolute: a few ulp of x - 1
    assert np.max(np.abs(got[~far] - want[~far]) / np.spacing(np.abs(x[~far] - 1.0) + 1e-300)) <= 4.0


def test_log_special_values_as_jnp_log():
    # XLA:CPU treats subnormal inputs as zero: jnp.log gives -inf there, and so must we.
    x = jnp.asarray([0.0, 5e-324, 1e-310, 1.0, np.inf, np.nan])
    got, want = np.asarray(jax.jit(log_positive)(x)), np.asarray(jax.jit(jnp.log)(x))
    np.testing.assert_array_equal(got, want)
    assert got[0] == -np.inf and got[3] == 0.0 and got[4] == np.inf and np.isnan(got[5])


def test_log_gradient_is_one_over_x():
    x = jnp.asarray([1e-6, 0.3, 7.0, 1e200])
    np.testing.assert_allclose(jax.vmap(jax.grad(log_positive))(x), 1.0 / x, rtol=1e-15)
    # forward mode and second order agree with jnp.log's
    np.testing.assert_allclose(jax.jacfwd(lambda y: log_positive(y).sum())(x), 1.0 / x, rtol=1e-15)
    np.testing.assert_allclose(jax.grad(jax.grad(lambda y: log_positive(y)))(0.3), -1.0 / 0.09, rtol=1e-14)


def test_float32_uses_the_library_log():
    x = jnp.asarray([1e-30, 0.5, 3.0, 1e30], jnp.float32)
    got = log_positive(x)
    assert got.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(got), np.asarray(jnp.log(x)))


@pytest.mark.parametrize("p", [0.3, 1.5, 1.9, 4.7])
def test_power_matches_numpy_and_its_gradients(p):
    x = np.exp(np.random.default_rng(1).uniform(np.log(1e-9), np.log(1e3), 1000))
    got = np.asarray(pow_positive(jnp.asarray(x), p))
    np.testing.assert_allclose(got, x**p, rtol=2e-14)
    gx, gp = jax.grad(lambda a, b: pow_positive(a, b), argnums=(0, 1))(0.37, p)
    np.testing.assert_allclose([gx, gp], [p * 0.37 ** (p - 1.0), 0.37**p * np.log(0.37)], rtol=1e-14)
