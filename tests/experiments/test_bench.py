"""The benchmark's numba reference agrees with jaxforce; the bench command runs end to end."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxforce as jf

numba = pytest.importorskip("numba", reason="numba is not installed (pip install jaxforce[bench])")

from experiments.bench import reference as R  # noqa: E402


@pytest.mark.parametrize("preset", ["default", "ideal"])
@pytest.mark.parametrize("with_noise", [False, True])
def test_reference_agrees_on_short_horizon(preset, with_noise):
    ctrl = jf.controller("proposed")
    params, world, ref = ctrl.default_params(), jf.world(preset), jf.sinusoid(1.0)
    n = 400
    noise = np.asarray(jax.random.normal(jax.random.PRNGKey(3), (n,))) if with_noise else np.zeros(n)
    F_j = np.asarray(jf.simulate(ctrl, params, world, ref, noise=jnp.asarray(noise), n_steps=n).traj.F)
    F_r = R.simulate_force(params, world, ref, noise)
    assert np.max(F_r) > 0.01  # the run does make contact
    assert np.max(np.abs(F_j - F_r)) <= 1e-9 * np.max(np.abs(F_r))


def test_reference_batch_matches_single_runs():
    ctrl = jf.controller("proposed")
    params, world, ref = ctrl.default_params(), jf.world(), jf.sinusoid(0.5)
    pv, cen, wid, st = R.pack(params, world, ref)
    n, N = 200, 3
    noise = np.asarray(jax.random.normal(jax.random.PRNGKey(0), (N, n)))
    PV = np.repeat(pv[None], N, 0)
    PV[:, R.IDX["kappa"]] *= np.array([1.0, 2.0, 3.0])
    sums = R.simulate_batch(PV, cen, wid, noise, st)
    for i in range(N):
        p = params.replace(rbf=params.rbf.replace(kappa=PV[i, R.IDX["kappa"]]))
        acc = jf.simulate(ctrl, p, world, ref, noise=jnp.asarray(noise[i]), n_steps=n, options=jf.SimOptions(record=False)).acc
        assert sums[i, 0] == n
        np.testing.assert_allclose(sums[i, 1], float(acc.sum_e2), rtol=1e-9)


def test_reference_refuses_unsupported_structure():
    ctrl = jf.controller("proposed")
    with pytest.raises(R.Unsupported):
        R.pack(ctrl.default_params(), jf.world("harsh"), jf.sinusoid(0.5))


def test_bench_command_runs_end_to_end(tmp_path):
    from jaxforce.cli import main

    skip = ["chunked", "grad", "float32", "sharded", "default_flags", "flops"]
    rc = main(["bench", "--quick", "--out", str(tmp_path), "--skip", *skip])
    assert rc == 0
    doc = json.loads((tmp_path / "bench.json").read_text())
    assert doc["summary"]["check_ok"] is True
    assert doc["results"]["check"]["noise_off"]["max_rel_diff"] <= 1e-9
    assert doc["results"]["single"]["reference"]["median_ms"] > 0
    assert doc["results"]["batch"]["cases"][0]["throughput_ratio"] > 0
    assert "Agreement with the reference" in (tmp_path / "bench.md").read_text()
    from jaxforce._xla.flags import cpu_has_avx512

    if cpu_has_avx512():  # the batch again with XLA's own vector width, for the wide-vector ratio
        assert "prefer_vector_width" not in doc["results"]["batch_default_width"]["worker"]["xla_flags"]
        assert "--xla_cpu_prefer_vector_width=512" in doc["results"]["batch"]["worker"]["xla_flags"]
        assert doc["summary"]["vector_width_ratio"] > 0


def test_micro_benchmark_runs_and_its_yardstick_exp_is_exact():
    from experiments.bench import micro

    res = micro.run(lanes=4, iterations=10, repeats=1)
    assert {r["function"] for r in res["rows"]} == set(micro.functions())
    assert all(r["ns_per_element"] > 0 for r in res["rows"])
    assert res["poly_exp_max_rel_err"] < 1e-15


def test_quick_check_compares_a_horizon_with_contact():
    """The agreement check of `bench --quick` (0.05 s single runs) compares forces of a run in contact:
    over the quick horizon itself the force is exactly 0, so the check runs at least 0.2 s."""
    from experiments.bench import measure

    res = measure.group_check({"duration": 0.05})
    assert res["n_steps"] >= round(measure.CHECK_MIN_DURATION / 1e-3)
    for case in ("noise_off", "same_noise"):
        assert res[case]["max_abs_F"] > 0.01 and res[case]["ok"], res[case]
    assert res["ok"]


def test_agreement_of_identically_zero_forces_is_refused():
    from experiments.bench import measure

    same = measure.agreement(np.zeros(50), np.zeros(50))
    assert same["ok"] is False and "identically zero" in same["refused"]
    assert measure.agreement(np.array([0.0, 0.1]), np.array([0.0, 0.1]))["ok"] is True
