import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

import jaxforce as jf


def test_solution_satisfies_equation_and_matches_scipy():
    rng = np.random.default_rng(3)
    for _ in range(5):
        k_mu, k_beta = rng.uniform(1, 2000), rng.uniform(1, 1e5)
        A = np.array([[-k_mu, -k_beta], [1.0, 0.0]])
        Q = np.diag(rng.uniform(0.1, 10.0, 2))
        P = np.asarray(jf.solve_lyapunov(jnp.asarray(A), jnp.asarray(Q)))
        np.testing.assert_allclose(A.T @ P + P @ A, -Q, atol=1e-9 * np.abs(Q).max() * max(1, k_beta / k_mu))
        np.testing.assert_allclose(P, scipy.linalg.solve_continuous_lyapunov(A.T, -Q), rtol=1e-8)
        assert np.all(np.linalg.eigvalsh(P) > 0)


def test_differentiable_in_A():
    Q = jnp.eye(2)

    def f(kmu):
        A = jnp.array([[-kmu, -50.0], [1.0, 0.0]])
        return jf.solve_lyapunov(A, Q)[0, 0]

    g = jax.grad(f)(10.0)
    fd = (f(10.0 + 1e-5) - f(10.0 - 1e-5)) / 2e-5
    np.testing.assert_allclose(g, fd, rtol=1e-6)
