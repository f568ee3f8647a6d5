"""Continuous Lyapunov equation ``A^T P + P A = -Q`` solved in JAX (differentiable)."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def solve_lyapunov(A: Array, Q: Array) -> Array:
    """Solve ``A^T P + P A = -Q`` for ``P`` (n x n, small n).

    Uses the Kronecker form ``(I kron A^T + A^T kron I) vec(P) = -vec(Q)``
    (column-major ``vec``), a dense solve that ``jax.grad`` differentiates in
    ``A`` and ``Q``. The result is symmetrised to remove round-off asymmetry.
    """
    n = A.shape[-1]
    eye = jnp.eye(n, dtype=A.dtype)
    M = jnp.kron(eye, A.T) + jnp.kron(A.T, eye)
    vecP = jnp.linalg.solve(M, -Q.T.reshape(-1))
    P = vecP.reshape(n, n).T
    return 0.5 * (P + P.T)
