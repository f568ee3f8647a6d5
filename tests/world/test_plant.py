import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf
from jaxforce.world import plant as P


def _smooth_plant():
    # no friction, no hysteresis: a smooth ODE for the order test
    return jf.Plant(friction=jf.Friction(F_c=0.0, F_s=0.0), hysteresis=jf.BoucWen(A=0.0, k_h=0.0))


def _integrate(p, mem, s, u, T, h):
    n = int(round(T / h))
    return jax.lax.fori_loop(0, n, lambda _, y: P.step(y, u, h, p, mem), s)


def test_rk4_fourth_order():
    p, mem = _smooth_plant(), jf.membrane()
    s0 = P.initial_state(2e-4)._replace(v=jnp.asarray(5e-3))
    T, u = 2e-3, 2.0
    ref = _integrate(p, mem, s0, u, T, 1e-6)
    errs = []
    for h in (2e-4, 1e-4, 5e-5):
        s = _integrate(p, mem, s0, u, T, h)
        errs.append(abs(float(s.x - ref.x)) + 1e-3 * abs(float(s.v - ref.v)))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(ratios > 12.0) and np.all(ratios < 20.0), (errs, ratios)  # 2^4 = 16


def test_passive_plant_out_of_contact_loses_energy():
    p, mem = jf.Plant(), jf.membrane()
    s = P.initial_state(-1e-3)._replace(v=jnp.asarray(-0.05))  # moving away, never touches
    E = [float(P.energy(s, p))]
    for _ in range(200):
        s = P.step(s, 0.0, 1e-4, p, mem)
        assert float(s.x) < 0.0
        E.append(float(P.energy(s, p)))
    assert np.all(np.diff(E) <= 0.0)
    assert E[-1] < 0.5 * E[0]


def test_lugre_stable_with_stiff_bristles():
    p = jf.world("harsh").plant
    s = P.initial_state(-1e-3)
    run = jax.jit(lambda s, u: jax.lax.fori_loop(0, 2000, lambda _, y: P.step(y, u, 1e-4, p, jf.membrane()), s))
    for u in (3.0, -3.0, 0.0):
        s = run(s, u)
        assert all(np.isfinite(np.asarray(v)) for v in s)
    # steady bristle deflection stays within g(v)/sigma0 (<= F_s / sigma0)
    assert abs(float(s.z_lg)) <= p.friction.F_s / p.friction.sigma0 + 1e-12


@pytest.mark.parametrize(
    "field,value", [("m", 0.0), ("m", -0.1), ("c", -1.0), ("k", -1.0), ("b", 0.0), ("m", float("nan"))]
)
def test_bad_plant_rejected(field, value):
    with pytest.raises(jf.ParameterError, match=f"Plant.{field}"):
        jf.Plant(**{field: value})


def test_bad_world_rejected():
    with pytest.raises(jf.ParameterError, match="World.Ts"):
        jf.World(Ts=0.0)
    with pytest.raises(jf.ParameterError, match="World.substeps"):
        jf.World(substeps=0)
    with pytest.raises(jf.ParameterError, match="world preset"):
        jf.world("gentle")
    with pytest.raises(jf.ParameterError, match="Friction.model"):
        jf.Friction(model="dahl")
