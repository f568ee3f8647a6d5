"""A cheap stand-in for :class:`tuning.objective.Objective` (no simulator): per-scenario closed-form losses,
for the statistical tests of the gradient estimators, the baseline's budget, resume and NaN handling."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from tuning.objective import PerScenario, _shift


class Sc(NamedTuple):
    """Fake scenarios: a centre ``c`` (N, d), a phase ``phi`` (N,), a noise ``key`` (unused), ``seed`` (N,)."""

    c: Any
    phi: Any
    key: Any
    seed: Any

    @property
    def size(self) -> int:
        return int(jnp.shape(self.c)[0])

    def take(self, idx):
        return Sc(*(jnp.asarray(a)[idx] for a in self))

    def with_keys(self, key):
        return self._replace(key=jax.vmap(lambda s: jax.random.fold_in(key, s))(jnp.asarray(self.seed)))


def scenarios(n: int, d: int, seed: int = 0, spread: float = 0.3) -> Sc:
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    c = 1.0 + spread * jax.random.normal(k1, (n, d))
    phi = jax.random.uniform(k2, (n,))
    return Sc(c, phi, jnp.stack([jax.random.PRNGKey(i) for i in range(n)]), jnp.arange(n, dtype=jnp.int32))


class _Values:
    def values(self, z):
        return {k: v for k, v in z.items() if jnp.size(v) == 1}


@dataclasses.dataclass(frozen=True)
class Fake:
    """``l_i(z) = 0.5 sum (x - c_i)^2 w + amp sum sin(x + phi_i)`` over the flattened ``z`` (``kind="smooth"``),
    or a unit step ``l_i(z) = H(x_0)`` (``kind="step"``: pathwise gradient 0, smoothed derivative the Gaussian
    density); ``nan_grad``: finite losses with a NaN gradient; ``nan_value``: scenario 0's loss is NaN;
    ``w_radius > 0``: the loss adds :meth:`barrier`, as :meth:`tuning.objective.Objective.loss` adds the certificate's."""

    kind: str = "smooth"
    amp: float = 0.05
    nan_grad: bool = False
    nan_value: bool = False
    w_radius: float = 0.0
    reparam: Any = _Values()

    @property
    def cfg(self):
        return SimpleNamespace(w_radius=self.w_radius)

    def barrier(self, params, sc: Sc):
        """A smooth stand-in for the certificate's barrier: ``w_radius mean(c_0) |x|^2``, at the unshifted point."""
        x = jnp.concatenate([jnp.ravel(params[k]) for k in sorted(params)])
        return self.w_radius * jnp.mean(sc.c[:, 0]) * jnp.sum(jnp.square(x))

    def params_at(self, z, boundary):
        return z

    def one(self, params, s: Sc) -> PerScenario:
        x = jnp.concatenate([jnp.ravel(params[k]) for k in sorted(params)])
        if self.kind == "step":
            J = jnp.where(x[0] > 0, 1.0, 0.0) + 0.0 * jnp.sum(x)
        else:
            w = jnp.arange(1, x.size + 1, dtype=x.dtype)
            J = 0.5 * jnp.sum(w * jnp.square(x - s.c[: x.size])) + self.amp * jnp.sum(jnp.sin(x + s.phi))
        if self.nan_grad:
            # sqrt(0) = 0: the value stays finite, its derivative (inf * 0) is NaN in forward and reverse mode
            J = J + jnp.sqrt(jnp.square(x[0] - x[0]))
        if self.nan_value:  # scenario 0's loss is NaN
            J = J + jnp.where(s.seed == 0, jnp.nan, 0.0)
        z0 = jnp.zeros_like(J)
        return PerScenario(J, z0, z0, z0, z0, z0, z0, jnp.zeros((), jnp.int32))

    def window_starts(self, params, s: Sc, windows: int):
        """No time axis: nothing to warm-start (the ``windowed`` estimator is ``pathwise`` here)."""
        return jnp.zeros((windows,))

    def one_windowed(self, params, s: Sc, starts) -> PerScenario:
        return self.one(params, s)

    def scenario_loss(self, J):
        return J

    def aggregate(self, J):
        return jnp.mean(J)

    def loss(self, z, sc, boundary, dz=None):
        if dz is None:
            per = jax.vmap(lambda s: self.one(z, s))(sc)
        else:
            per = jax.vmap(lambda d, s: self.one(_shift(z, d), s))(dz, sc)
        return self.aggregate(per.J) + self.barrier(z, sc), per

    def loss_and_grad(self, *a, **k):  # pragma: no cover - the clipped legacy path is tested on the simulator
        raise NotImplementedError


GAINS = ["gains.mu", "gains.alpha", "gains.beta", "rbf.kappa", "smc.rho", "smc.theta"]
"""The proposed controller's six tuned gains, as the shipped configs name them."""


def config_data(**over) -> dict:
    """A small tuning config as a dict (``tuning.config.from_dict``): the six gains, 0.2 s runs at 1 Hz, one
    optimiser step, no baseline; each keyword replaces a table's fields (a dict) or a top-level value."""
    base = {
        "tune": {"params": GAINS},
        "train": {"freqs": [1.0], "duration": 0.2, "seeds": [0]},
        "heldout": {"freqs": [1.0], "duration": 0.2, "membranes": ["two_layer"], "n_sampled": 0, "seeds": [100]},
        "optimizer": {"iterations": 1, "lr": 0.1, "eval_every": 0},
        "baseline": {"method": "none"},
    }
    for k, v in over.items():
        if isinstance(v, dict):
            base.setdefault(k, {}).update(v)
        else:
            base[k] = v
    return base
