"""The benchmark's measurements, each group in a fresh worker process.

Every group runs in its own ``python -m experiments.bench.worker`` process so
that its XLA flags (fast or default, number of host devices), its precision
(float64 or float32) and its peak memory are its own. Inside a group, timings
are taken after compilation, over ``repeats`` calls, and reported as median,
min and max; compilation is timed separately (first call minus a warm call).
jaxforce and the numba reference are timed interleaved, call by call, so that
load from other processes on the machine affects both alike.

Groups:

* ``check``: jaxforce vs the reference on the force trajectory (noise off and
  with identical noise samples), over at least ``CHECK_MIN_DURATION`` s so that
  the needle is in contact; the speed numbers are refused if they differ or if
  the compared force is identically zero (nothing would have been compared).
* ``single``: one 5 s simulation, jaxforce vs the reference; with the default
  XLA flags as well (``single_default``) and ablations of the optimisations.
* ``batch``: throughput for several N (vmap and chunked ``lax.map``, on one
  device and sharded over all host devices) vs the reference with
  ``numba.prange``; peak RSS.
* ``grad``: one gradient of the tracking loss (reverse mode with and without
  checkpointing, forward mode for 5 gains) vs one forward run; peak RSS.
* ``flops``: XLA's flop count of one control step and the machine's peak.

float32 is not a group of its own: ``single`` and ``batch`` with
``dtype="float32"`` run with ``jax_enable_x64`` off.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any, Callable

GAIN_NAMES = ("mu", "alpha", "beta", "kappa", "rho")
AGREE_RTOL = 1e-9
CHECK_MIN_DURATION = 0.2  # s: the default world's needle touches the membrane after ~0.06 s


# ---------------------------------------------------------------------------
# small utilities (no JAX needed)


def stats(ts: list[float]) -> dict:
    """Median, min, max and count of a list of durations, in ms."""
    ms = [1e3 * t for t in ts]
    return {"median_ms": statistics.median(ms), "min_ms": min(ms), "max_ms": max(ms), "n": len(ms)}


def _proc_status_mb(field: str) -> float:
    """A ``kB`` field of ``/proc/self/status`` (Linux), MiB; NaN if the field is missing."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")  # pragma: no cover


def rss_mb() -> float:
    """Current resident set size, MiB."""
    return _proc_status_mb("VmRSS")


def peak_rss_mb() -> float:
    """Peak resident set size since the last :func:`reset_peak_rss`, MiB."""
    return _proc_status_mb("VmHWM")


def reset_peak_rss() -> None:
    """Reset the kernel's peak-RSS counter (Linux ``clear_refs``); a no-op elsewhere."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:  # pragma: no cover
        pass


def timed(fn: Callable[[], Any], block: Callable[[Any], Any]) -> tuple[float, Any]:
    t = time.perf_counter()
    out = block(fn())
    return time.perf_counter() - t, out


def cpu_seconds() -> float:
    """CPU time of this process (all threads), s."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


# ---------------------------------------------------------------------------
# the worker side (runs inside a worker process; imports JAX)


def _setup(cfg: dict):
    import jax

    jax.config.update("jax_enable_x64", cfg.get("dtype", "float64") == "float64")
    import jaxforce as jf

    ctrl = jf.controller("proposed")
    params = ctrl.default_params()
    world = jf.world("default")
    ref = jf.sinusoid(0.5)
    return jax, jf, ctrl, params, world, ref


def _noise(jax, n_runs: int | None, n_steps: int, seed: int = 1):
    shape = (n_steps,) if n_runs is None else (n_runs, n_steps)
    return jax.random.normal(jax.random.PRNGKey(seed), shape)


def agreement(F_j, F_r) -> dict:
    """Max relative difference of two force trajectories (N) and whether they agree to ``AGREE_RTOL``.

    Two trajectories that are identically zero (no contact) do not count as agreeing: ``ok`` is
    False with a ``refused`` reason, since nothing was compared.
    """
    import numpy as np

    peak = float(np.max(np.abs(F_r)))
    rel = float(np.max(np.abs(F_j - F_r)) / max(peak, 1e-300))
    out = {"max_rel_diff": rel, "max_abs_F": peak, "ok": bool(rel <= AGREE_RTOL and np.all(np.isfinite(F_j)))}
    if not peak > 0.0:
        out["ok"] = False
        out["refused"] = "the reference force is identically zero (no contact): nothing was compared"
    return out


def group_check(cfg: dict) -> dict:
    """Force trajectories of jaxforce and the reference, noise off and with identical noise, over
    ``max(cfg["duration"], CHECK_MIN_DURATION)`` s."""
    import numpy as np

    from . import reference as R

    jax, jf, ctrl, params, world, ref = _setup(cfg)
    n = int(round(max(cfg["duration"], CHECK_MIN_DURATION) / world.Ts))
    out = {}
    for case, noise in (("noise_off", np.zeros(n)), ("same_noise", np.asarray(_noise(jax, None, n)))):
        res = jf.simulate(ctrl, params, world, ref, noise=jax.numpy.asarray(noise), n_steps=n)
        out[case] = agreement(np.asarray(res.traj.F), R.simulate_force(params, world, ref, noise))
    out["ok"] = all(v["ok"] for v in out.values())
    out["rtol"] = AGREE_RTOL
    out["n_steps"] = n
    return out


def group_single(cfg: dict) -> dict:
    """One simulation of ``duration`` s: jaxforce vs the reference, interleaved; optional ablations."""
    import numpy as np

    jax, jf, ctrl, params, world, ref = _setup(cfg)
    n = int(round(cfg["duration"] / world.Ts))
    reps = cfg["repeats"]
    noise = _noise(jax, None, n)
    block = jax.block_until_ready

    def jf_call(opts=jf.SimOptions(), w=world):
        return lambda: jf.simulate(ctrl, params, w, ref, noise=noise, n_steps=n, options=opts)

    variants = {"record": jf_call(), "sums_only": jf_call(jf.SimOptions(record=False))}
    if cfg.get("ablations"):
        general_nu = world.replace(membrane=world.membrane.replace(nu=np.nextafter(1.5, 2.0)))
        variants.update({
            "general_pow": jf_call(w=general_nu),
            "unroll_substeps_10": jf_call(jf.SimOptions(unroll_substeps=10)),
            "unroll_4": jf_call(jf.SimOptions(unroll=4)),
        })
    out: dict = {"n_steps": n, "substeps": world.substeps}
    for name, fn in variants.items():
        t_first, _ = timed(fn, block)
        t_warm, _ = timed(fn, block)
        out[f"jaxforce_{name}"] = {"compile_s": max(t_first - t_warm, 0.0), "first_call_s": t_first}
    ref_fn = None
    if cfg.get("reference", True):
        from . import reference as R

        noise_np = np.asarray(noise)
        t_first, _ = timed(lambda: R.simulate_force(params, world, ref, noise_np), lambda x: x)
        ref_fn = lambda: R.simulate_force(params, world, ref, noise_np)  # noqa: E731
        t_warm, _ = timed(ref_fn, lambda x: x)
        # numba caches its machine code on disk (cache=True): this is compile or cache load.
        out["reference"] = {"compile_s": max(t_first - t_warm, 0.0)}
    times: dict[str, list[float]] = {k: [] for k in variants}
    times["reference"] = []
    for _ in range(reps):
        for name, fn in variants.items():
            times[name].append(timed(fn, block)[0])
        if ref_fn is not None:
            times["reference"].append(timed(ref_fn, lambda x: x)[0])
    for name in variants:
        out[f"jaxforce_{name}"].update(stats(times[name]))
    if ref_fn is not None:
        out["reference"].update(stats(times["reference"]))
        out["ratio_median"] = out["jaxforce_record"]["median_ms"] / out["reference"]["median_ms"]
        out["ratio_min"] = out["jaxforce_record"]["min_ms"] / out["reference"]["min_ms"]
    if cfg.get("return_F"):
        res = variants["record"]()
        out["F"] = np.asarray(res.traj.F, dtype=np.float64).tolist()
    return out


def _batched_fn(jax, jf, ctrl, params, world, ref, n_steps: int, sharded: bool, chunk: int = 0):
    """``f(kappa (N,), noise (N, n_steps)) -> sum_e2 (N,)``, jitted, batched by the one batch runner.

    ``chunk > 0``: ``jaxforce.batch.vmap_runs(..., group=chunk)``, ``lax.map``
    over vmapped groups (with the layout hints, as sweeps run); 0: one plain vmap.
    """
    from jaxforce.batch import vmap_runs

    opts = jf.SimOptions(record=False)

    def one(kappa, noise):
        p = params.replace(rbf=params.rbf.replace(kappa=kappa))
        return jf.simulate(ctrl, p, world, ref, noise=noise, n_steps=n_steps, options=opts).acc.sum_e2

    f = vmap_runs(one, group=chunk)
    if not sharded:
        return jax.jit(f), None
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

    # shard_map: each device runs its slice of the batch with the same local
    # program (vmap or chunked lax.map), no communication.
    mesh = Mesh(jax.devices(), ("runs",))
    s1, s2 = NamedSharding(mesh, P("runs")), NamedSharding(mesh, P("runs", None))
    local = jax.shard_map(f, mesh=mesh, in_specs=(P("runs"), P("runs", None)), out_specs=P("runs"), check_vma=False)
    return jax.jit(local, in_shardings=(s1, s2), out_shardings=s1), (s1, s2)


BATCH_VARIANTS = ("vmap", "vmap_sharded", "chunked", "chunked_sharded")


def group_batch(cfg: dict) -> dict:
    """Throughput of N runs of ``batch_duration`` s: jaxforce variants vs numba prange, interleaved.

    Variants: ``vmap`` (one device), ``vmap_sharded`` (``shard_map`` over all
    host devices), ``chunked`` (``lax.map`` over chunks of ``chunk`` vmapped
    runs) and ``chunked_sharded``. All run in this one process, call by call
    alternating with the reference, so machine load affects them alike.
    """
    import numpy as np

    jax, jf, ctrl, params, world, ref = _setup(cfg)
    n = int(round(cfg["batch_duration"] / world.Ts))
    block = jax.block_until_ready
    n_dev = len(jax.devices())
    chunk = cfg["chunk"]
    wanted = cfg.get("variants", BATCH_VARIANTS)
    variants = {}
    for name in wanted:
        sharded = name.endswith("_sharded")
        if sharded and n_dev < 2:
            continue
        variants[name] = _batched_fn(jax, jf, ctrl, params, world, ref, n, sharded, chunk if "chunked" in name else 0)
    R = None
    if cfg.get("reference", True):
        from . import reference as R

        pv, cen, wid, structure = R.pack(params, world, ref)
    out: dict = {"n_steps": n, "devices": n_dev, "chunk": chunk, "variants": list(variants), "cases": []}
    for N in cfg["sizes"]:
        kappa = params.rbf.kappa * (1.0 + 0.5 * np.linspace(0.0, 1.0, N))
        noise = _noise(jax, N, n)
        case: dict = {"N": N}
        calls = {}
        for name, (f, shardings) in variants.items():
            if shardings is not None and N % n_dev:
                continue
            args = (jax.numpy.asarray(kappa), noise)
            if shardings is not None:
                args = tuple(jax.device_put(a, s) for a, s in zip(args, shardings))
            base_rss = rss_mb()
            reset_peak_rss()
            t_first, _ = timed(lambda: f(*args), block)
            t_warm, jres = timed(lambda: f(*args), block)
            # peak RSS increase over the RSS before the first call (compile + run)
            case[name] = {"compile_s": max(t_first - t_warm, 0.0), "peak_rss_mb": max(peak_rss_mb() - base_rss, 0.0)}
            case[name]["_sum"] = np.asarray(jres)
            calls[name] = (lambda f=f, args=args: f(*args))
        if R is not None:
            PV = np.repeat(pv[None], N, 0)
            PV[:, R.IDX["kappa"]] = kappa
            noise_np = np.asarray(noise)
            ref_call = lambda: R.simulate_batch(PV, cen, wid, noise_np, structure)  # noqa: E731
            t0, rres = timed(ref_call, lambda x: x)
            case["reference"] = {"first_call_s": t0}
            for name in calls:
                jsum = case[name]["_sum"]
                case[name]["max_rel_diff_sum_e2"] = float(np.max(np.abs(jsum - rres[:, 1]) / np.abs(rres[:, 1])))
        for name in calls:
            del case[name]["_sum"]
        reps = max(3, min(cfg["repeats"], int(cfg["max_seconds"] * 1e6 / max(N * n, 1))))
        times: dict[str, list[float]] = {k: [] for k in calls}
        cpu: dict[str, float] = {k: 0.0 for k in calls}
        tr: list[float] = []
        cpu_ref = 0.0
        # At the largest N (with cfg["dgemm"]: the batch whose best variant the floor is compared with)
        # the dense peak that sets the flop floor is measured here too, interleaved with the batched
        # calls, so that the floor ratio is a ratio of two rates taken together.
        dgemm = _dgemm_call(jax, DGEMM_N) if N == max(cfg["sizes"]) and cfg.get("dgemm") else None
        td: list[float] = []
        for _ in range(reps):
            for name, call in calls.items():
                c0 = cpu_seconds()
                times[name].append(timed(call, block)[0])
                cpu[name] += cpu_seconds() - c0
            if dgemm is not None:
                td.append(timed(dgemm, block)[0])
            if R is not None:
                c0 = cpu_seconds()
                tr.append(timed(ref_call, lambda x: x)[0])
                cpu_ref += cpu_seconds() - c0
        if td:
            case["dgemm"] = {"n": DGEMM_N, "peak_flops": 2.0 * DGEMM_N**3 / min(td),
                             "median_flops": 2.0 * DGEMM_N**3 / statistics.median(td), "calls": len(td)}
        # cores_used = CPU time / wall time: how many cores a variant actually got
        # (below the core count when other processes load the machine).
        for name in calls:
            case[name].update(stats(times[name]))
            case[name]["run_steps_per_s"] = N * n / (case[name]["median_ms"] / 1e3)
            case[name]["cores_used"] = cpu[name] / sum(times[name])
        if calls:
            case["best"] = max(calls, key=lambda k: case[k]["run_steps_per_s"])
        if tr:
            case["reference"].update(stats(tr))
            case["reference"]["cores_used"] = cpu_ref / sum(tr)
            case["reference"]["run_steps_per_s"] = N * n / (case["reference"]["median_ms"] / 1e3)
            case["throughput_ratio"] = case[case["best"]]["run_steps_per_s"] / case["reference"]["run_steps_per_s"]
        case["repeats"] = reps
        out["cases"].append(case)
    return out


def group_grad(cfg: dict) -> dict:
    """Gradient of the tracking loss in the 5 scalar gains vs one forward run."""
    jax, jf, ctrl, params, world, ref = _setup(cfg)
    jnp = jax.numpy
    n = int(round(cfg["duration"] / world.Ts))
    noise = _noise(jax, None, n)
    block = jax.block_until_ready
    theta0 = jnp.array([params.gains.mu, params.gains.alpha, params.gains.beta, params.rbf.kappa, params.smc.rho])

    def loss(theta, opts):
        p = params.replace(
            gains=params.gains.replace(mu=theta[0], alpha=theta[1], beta=theta[2]),
            rbf=params.rbf.replace(kappa=theta[3]),
            smc=params.smc.replace(rho=theta[4]),
        )
        acc = jf.simulate(ctrl, p, world, ref, noise=noise, n_steps=n, options=opts).acc
        return acc.sum_e2 / acc.n

    plain, ckpt = jf.SimOptions(record=False), jf.SimOptions(record=False, checkpoint=True)
    fns = {
        "forward": jax.jit(lambda th: loss(th, plain)),
        "grad_reverse": jax.jit(jax.grad(lambda th: loss(th, plain))),
        "grad_reverse_checkpoint": jax.jit(jax.grad(lambda th: loss(th, ckpt))),
        "grad_forward_jacfwd": jax.jit(jax.jacfwd(lambda th: loss(th, plain))),
    }
    out: dict = {"n_steps": n, "gains": list(GAIN_NAMES)}
    base_rss = rss_mb()
    grads = {}
    for name, fn in fns.items():
        reset_peak_rss()
        t_first, _ = timed(lambda: fn(theta0), block)
        t_warm, g = timed(lambda: fn(theta0), block)
        out[name] = {"compile_s": max(t_first - t_warm, 0.0), "peak_rss_mb": peak_rss_mb() - base_rss}
        grads[name] = g
    times = {k: [] for k in fns}
    for _ in range(cfg["repeats"]):
        for name, fn in fns.items():
            times[name].append(timed(lambda: fn(theta0), block)[0])
    for name in fns:
        out[name].update(stats(times[name]))
        if name != "forward":
            out[name]["ratio_to_forward"] = out[name]["median_ms"] / out["forward"]["median_ms"]
    import numpy as np

    g_rev = np.asarray(grads["grad_reverse"])
    out["grad"] = g_rev.tolist()
    scale = np.maximum(np.abs(g_rev), 1e-300)
    out["grad_agreement_rel"] = {
        k: float(np.max(np.abs(np.asarray(grads[k]) - g_rev) / scale))
        for k in ("grad_reverse_checkpoint", "grad_forward_jacfwd")
    }
    return out


DGEMM_N = 2048  # the dense matmul that measures the machine's practical float64 peak


def _dgemm_call(jax, n: int):
    """A compiled, warmed ``(n, n) @ (n, n)`` float64 matmul on all cores, as a zero-argument call."""
    a = jax.numpy.ones((n, n)) * 1.0001
    mm = jax.jit(lambda x: x @ x)
    jax.block_until_ready(mm(a))
    return lambda: mm(a)


def group_flops(cfg: dict) -> dict:
    """XLA's flop count of one control step and the machine's measured dense peak.

    XLA's cost analysis counts a while loop's body once, whatever its trip
    count, so the step is counted piece by piece without loops: the controller
    step once, the plant's RK4 step ``substeps`` times, contact force, drive
    and sensors once.
    """
    jax, jf, ctrl, params, world, ref = _setup(cfg)
    jnp = jax.numpy
    from jaxforce.world import plant as plant_mod
    from jaxforce.world.contact import contact_force, static_exponent
    from jaxforce.controllers.base import Measurement, RefSample

    mem = world.membrane
    nu = static_exponent(mem.nu)
    if nu is not None:
        mem = mem.replace(nu=nu)  # as in jaxforce.simulate
    z = jnp.zeros(())
    ps = plant_mod.initial_state(z + 1e-4)
    st = ctrl.init(params)
    h = world.Ts / world.substeps

    def count(fn, *args):
        # The unoptimised HLO: fusion duplicates arithmetic, which is not work the model needs.
        ca = jax.jit(fn).lower(*args).cost_analysis()
        ca = ca[0] if isinstance(ca, (list, tuple)) else ca
        return float(ca.get("flops", 0.0)), float(ca.get("transcendentals", 0.0))

    pieces = {
        # u and the new controller state (learning law, filters, SMC gain): both are work of every step.
        # (Counting u alone let XLA drop the state update as dead code: 113 flops fewer.)
        "controller": count(lambda s, F: ctrl.step(params, s, Measurement(F, F * 1e-3), RefSample(F, F), world.Ts)[:2],
                            st, z + 0.1),
        "plant_rk4_substep": count(lambda s, u: plant_mod.step(s, u, h, world.plant, mem), ps, z + 1.0),
        "contact": count(lambda s: contact_force(s.x, s.v, mem), ps),
        "drive": count(lambda u: jf.drive_output(u, world.plant.drive), z + 1.0),
    }
    mult = {"controller": 1, "plant_rk4_substep": world.substeps, "contact": 2, "drive": 1}
    fl = sum(pieces[k][0] * mult[k] for k in pieces)
    tr = sum(pieces[k][1] * mult[k] for k in pieces)
    n = DGEMM_N
    mm = _dgemm_call(jax, n)
    ts = [timed(mm, jax.block_until_ready)[0] for _ in range(5)]
    peak = 2.0 * n**3 / min(ts)
    # exp/tanh/sqrt/pow are "transcendentals" in XLA's count, not flops; each
    # costs about 20 flops in XLA's vectorised polynomial expansions.
    weight = 20.0
    return {
        "pieces": {k: {"flops": v[0], "transcendentals": v[1], "times": mult[k]} for k, v in pieces.items()},
        "flops_per_step": fl,
        "transcendentals_per_step": tr,
        "flop_equivalents_per_step": fl + weight * tr,
        "transcendental_weight": weight,
        "dgemm_peak_flops": peak,
        "cpu_count": os.cpu_count(),
        "note": "peak = best of 5 float64 2048^3 matmuls on all cores (a practical, not theoretical, peak)",
    }


GROUPS = {
    "check": group_check,
    "single": group_single,
    "batch": group_batch,
    "grad": group_grad,
    "flops": group_flops,
}


# ---------------------------------------------------------------------------
# the orchestrating side (no JAX import)


def run_group(group: str, cfg: dict, *, fast: bool = True, n_devices: int = 1, vector_width: int | None = None,
              timeout: float = 1800) -> dict:
    """Run one group in a fresh worker process with the given XLA flags; returns its JSON result.

    ``vector_width``: as in :func:`jaxforce._xla.flags.xla_flags` (None: the entry points' choice).
    """
    from jaxforce._xla.flags import xla_flags

    env = dict(os.environ)
    env["XLA_FLAGS"] = xla_flags(fast=fast, n_devices=n_devices, vector_width=vector_width)
    env["JAXFORCE_FAST_CPU_LOOPS"] = "1" if fast else "0"  # the default-flags group is deliberate: no warning
    env.setdefault("PYTHONHASHSEED", "0")
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.bench.worker", group, json.dumps(cfg)],
        capture_output=True, text=True, env=env, timeout=timeout, cwd=root,
    )
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout)[-3000:]
        return {"error": f"worker {group} failed (rc {proc.returncode}):\n{tail}"}
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["worker"] = {"xla_flags": env["XLA_FLAGS"], "wall_s": time.perf_counter() - t0, **result.get("worker", {})}
    return result
