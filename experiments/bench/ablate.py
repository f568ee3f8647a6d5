"""Where the time of a batched run goes: same-process A/B timings of variants of the loop.

    python -m experiments.bench.ablate                 # N = 4096, 200 steps, writes experiments/bench/results/ablate.{json,md}
    python -m experiments.bench.ablate --n 1024 --steps 500 --swept-nu
    python -m experiments.bench.ablate --map-batch 32   # the sweep runner's grouped structure

Each variant patches one piece of the model *before* its function is traced
(``jax.clear_caches()`` between variants, so nothing is reused), and all
variants are compiled in this one process and then timed interleaved, call
by call, so that machine load affects them alike (the machine is noisy:
separate processes differ by 10-20 %). Variants that remove a piece of the
model give wrong results on purpose: only their times matter. The
``SAME_MODEL`` variants are previous formulations of the same model, which
must give the same sums as the current one to rounding (the script checks
and prints it): ``rbf_reductions`` (``jnp.sum`` over the 3 RBF coordinates,
``w @ phi``), ``rbf_output_chain`` (``u_NN = w . phi`` as the unrolled chain
``dot_last``, which XLA recomputes in every kernel that needs ``u``), ``rbf_strided_centres`` (the distance to the ``(n, 3)``
centres as ``sum_last``, reading them in stride-3 columns), ``rbf_runs_first`` (the RBF step batched by
vmap's own rule, ``(runs, 28)`` arrays, instead of :func:`jaxforce.controllers.rbfnn.step`'s runs-last
rule; the four ``rbf_*`` variants all use vmap's own batching), ``plant_unstacked`` (RK4 on the ``PlantState`` pytree, three
arrays per stage) and ``library_log`` (the general power with XLA's float64
``log``; differs from base only with ``--swept-nu``) and ``keep_recomputed``
(no :func:`jaxforce._xla.layout.computed_once` hint on the status predicate) and ``contact_recomputed``
(each substep's first RK4 stage evaluates the contact force again instead of taking the one the
previous substep computed for the amplifier: five Hunt-Crossley evaluations per substep, not four)
and ``carry_runs_first`` (no :func:`jaxforce._xla.layout.runs_minor` layout hint on the loop's carry:
XLA keeps a small batch's carried ``(runs, 28)`` RBF weights row-major) and ``finite_test_runs_first``
(the finiteness test of the new state without that hint: XLA transposes the new weights back for it).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

VARIANTS = ("base", "rbf_reductions", "rbf_output_chain", "rbf_strided_centres", "rbf_runs_first", "plant_unstacked", "library_log", "keep_recomputed",
            "contact_recomputed", "carry_runs_first", "finite_test_runs_first", "no_friction", "substeps_5",
            "no_rbf_features")
# Previous formulations of the same model: their sums must agree with base (to rounding).
SAME_MODEL = ("rbf_reductions", "rbf_output_chain", "rbf_strided_centres", "rbf_runs_first", "plant_unstacked", "library_log", "keep_recomputed",
              "contact_recomputed", "carry_runs_first", "finite_test_runs_first")


def _swap(obj, attr: str, value):
    """Set ``obj.attr = value``; returns the function that restores the previous value."""
    old = getattr(obj, attr)
    setattr(obj, attr, value)
    return lambda: setattr(obj, attr, old)


def _rbf_plain(learning, rbfnn, features, dot):
    """Patch the controller's RBF step to the plain formulation (vmap's own batching: runs first)
    built from ``features`` and the inner product ``dot``; returns the undo function."""

    def step(p, w, chi, s, Ts):
        phi = features(p, chi)
        return dot(w, phi), rbfnn.learn(p, w, phi, s, Ts)

    return _swap(learning, "rbf_step", step)


def _patch(name: str):
    """Apply variant ``name``; returns the function that undoes it."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxforce.world import contact, plant
    from jaxforce._xla.layout import dot_last, dot_stored, sum_last
    from jaxforce.controllers import learning, rbfnn

    sim = sys.modules["jaxforce.simulate"]
    if name == "rbf_reductions":
        def features(p, chi):
            d2 = jnp.sum(jnp.square(chi / p.scale - p.centres), axis=-1)
            phi = jnp.exp(-d2 / jnp.square(p.widths))
            return jnp.concatenate([jnp.ones_like(phi[:1]), phi])

        return _rbf_plain(learning, rbfnn, features, lambda a, b: a @ b)
    if name == "rbf_output_chain":
        return _rbf_plain(learning, rbfnn, rbfnn.features, dot_last)
    if name == "rbf_strided_centres":
        def features(p, chi):  # the distance over the (n, 3) centres (stride-3 columns), as sum_last
            d2 = sum_last(jnp.square(chi / p.scale - p.centres))
            phi = jnp.exp(-d2 / jnp.square(p.widths))
            return jnp.concatenate([jnp.ones_like(phi[:1]), phi])

        return _rbf_plain(learning, rbfnn, features, dot_stored)
    if name == "rbf_runs_first":
        return _rbf_plain(learning, rbfnn, rbfnn.features, dot_stored)
    if name == "plant_unstacked":
        def step(s, u_drive, h, p, mem, F0=None):  # RK4 on the PlantState pytree: three arrays per stage
            return plant.rk4(lambda y: plant.derivative(y, u_drive, p, mem), s, h)

        return _swap(plant, "step", step)
    if name == "library_log":
        f0 = contact._pow
        return _swap(contact, "_pow", lambda x, p: f0(x, p) if isinstance(p, (int, float)) else jnp.exp(p * jnp.log(x)))
    if name == "keep_recomputed":
        return _swap(sim, "computed_once", lambda pred: pred)
    if name == "contact_recomputed":
        f0 = plant.step
        return _swap(plant, "step", lambda s, u_drive, h, p, mem, F0=None: f0(s, u_drive, h, p, mem))
    if name == "carry_runs_first":
        return _swap(sim, "runs_minor", lambda x: x)
    if name == "finite_test_runs_first":
        def finite(tree):
            leaves = jax.tree_util.tree_leaves(tree)
            return jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in leaves]))

        return _swap(sim, "_finite", finite)
    if name == "no_friction":
        return _swap(plant, "friction_force", lambda v, z, f: 0.0 * v)
    if name == "substeps_5":
        f0 = sim.control_period

        def control_period(controller, params, world, *a, **k):
            return f0(controller, params, world.replace(substeps=5), *a, **k)

        return _swap(sim, "control_period", control_period)
    if name == "no_rbf_features":
        undo_f = _swap(rbfnn, "features", lambda p, chi: jnp.concatenate([jnp.ones_like(chi[:1]), 0.0 * p.widths + chi[0]]))
        undo_r = _swap(rbfnn, "_features_runs_last", lambda p, bp, chi, runs: jnp.concatenate(
            [jnp.ones_like(chi[:1]), jnp.zeros((np.shape(p.widths)[-1], 1)) + chi[0]]))
        return lambda: (undo_r(), undo_f())
    return lambda: None


def run(n: int, steps: int, repeats: int, swept_nu: bool, variants=VARIANTS, map_batch: int | tuple = 0,
        all_metrics: bool = False) -> dict:
    """Time every variant; ``map_batch > 0``: ``lax.map`` over vmapped groups of that many runs (the
    sweep runner's structure on CPU, one kernel per group's time loop) instead of one plain vmap.

    A tuple of group sizes times every variant with each of them (rows ``"<variant>@<size>"``,
    0 meaning one vmap), interleaved with the rest: a same-process A/B of the group size.
    ``all_metrics``: each run returns every metric and its status, as a sweep point does (otherwise
    only its sum of squared errors, and XLA drops the other accumulators).
    """
    sizes = tuple(map_batch) if isinstance(map_batch, (tuple, list)) else (map_batch,)
    jobs = [(v, mb, v if len(sizes) == 1 else f"{v}@{mb}") for v in variants for mb in sizes]
    first = jobs[0][2]
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxforce as jf

    ctrl = jf.controller("proposed")
    params = ctrl.default_params()
    world = jf.world("default")
    ref = jf.sinusoid(0.5)
    lam = jnp.linspace(1e4, 4e4, n)
    nus = jnp.linspace(1.3, 1.7, n)
    seeds = jnp.arange(n)

    def one(lam_i, nu_i, seed):
        mem = world.membrane.replace(lam=lam_i, nu=nu_i) if swept_nu else world.membrane.replace(lam=lam_i)
        r = jf.simulate(ctrl, params, world.replace(membrane=mem), ref, jax.random.PRNGKey(seed), n_steps=steps,
                        options=jf.SimOptions(record=False), allow_unstable=True)
        if not all_metrics:
            return r.acc.sum_e2
        return {"sum_e2": r.acc.sum_e2, **jf.from_accumulators(r.acc)._asdict(), "code": r.status.code}

    fns, sums, compile_s = {}, {}, {}
    for name, mb, key in jobs:
        jax.clear_caches()
        undo = _patch(name)
        try:
            t0 = time.perf_counter()
            batched = (jax.vmap(one) if not mb else
                       (lambda *a, mb=mb: jax.lax.map(lambda t: one(*t), a, batch_size=mb)))
            fns[key] = jax.jit(batched).lower(lam, nus, seeds).compile()
            compile_s[key] = time.perf_counter() - t0
        finally:
            undo()
        out = fns[key](lam, nus, seeds)
        sums[key] = np.asarray(out["sum_e2"] if all_metrics else out)
    times = {k: [] for k in fns}
    cpu = {k: 0.0 for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            jax.block_until_ready(f(lam, nus, seeds))
            times[k].append(time.perf_counter() - t0)
            cpu[k] += time.process_time() - c0
    base = statistics.median(times[first])
    rows = []
    for k in fns:
        med = statistics.median(times[k])
        rows.append({
            "variant": k, "ns_per_run_step": med / (n * steps) * 1e9, "share_of_base": med / base,
            "speedup_vs_base": base / med, "min_ms": 1e3 * min(times[k]), "max_ms": 1e3 * max(times[k]),
            "compile_s": compile_s[k], "cores_used": cpu[k] / sum(times[k]),
            "max_rel_diff_sum_e2_vs_base": float(np.max(np.abs(sums[k] - sums[first]) / np.abs(sums[first]))),
        })
    return {"n": n, "steps": steps, "repeats": repeats, "swept_nu": swept_nu,
            "map_batch": sizes[0] if len(sizes) == 1 else list(sizes), "all_metrics": all_metrics,
            "devices": len(jax.devices()),
            "dtype": str(jnp.result_type(float)), "rows": rows}


DESCR = {
    "base": "current loop (10 RK4 substeps)",
    "rbf_reductions": "previous RBF formulation (jnp.sum, w @ phi)",
    "rbf_output_chain": "previous RBF output (u_NN as an unrolled chain, recomputed in each consumer)",
    "rbf_strided_centres": "previous RBF distance (centres read as stride-3 columns)",
    "rbf_runs_first": "previous RBF batching (vmap's own: runs first, (runs, 28) arrays)",
    "plant_unstacked": "previous plant formulation (x, v, z_bw as three arrays through RK4)",
    "library_log": "previous general power (XLA's float64 log, a scalar library call)",
    "keep_recomputed": "previous status select (the keep predicate recomputed in every output kernel)",
    "contact_recomputed": "previous substep (contact force evaluated again in the first RK4 stage: 5 per substep)",
    "carry_runs_first": "previous carry layout (no runs-minor hint: the carried RBF weights row-major)",
    "finite_test_runs_first": "previous finiteness test (the new RBF weights transposed back to (runs, 28) for it)",
    "no_friction": "friction force removed (exp + tanh per RK4 stage)",
    "substeps_5": "5 instead of 10 RK4 substeps",
    "no_rbf_features": "RBF features replaced by a constant",
}


def _describe(key: str) -> str:
    name, _, mb = key.partition("@")
    text = DESCR.get(name, name)
    return text if not mb else text + (", one vmap" if mb == "0" else f", groups of {mb}")


def _structure(res: dict) -> str:
    """How the runs were batched: one vmap, groups of one size, or several sizes compared."""
    mb = res.get("map_batch", 0)
    if isinstance(mb, list):
        return "group sizes " + " / ".join(str(m) for m in mb) + " (0: one vmap)"
    return f"lax.map over vmapped groups of {mb}" if mb else "one vmap"


def markdown(res: dict) -> str:
    head = (f"# Batched-run ablation\n\nN = {res['n']} runs x {res['steps']} steps, {res['dtype']}, "
            f"{res['devices']} device(s), nu {'swept' if res['swept_nu'] else 'fixed at 1.5'}, {_structure(res)}, "
            f"{'every metric' if res.get('all_metrics') else 'only sum e^2'} returned; medians of "
            f"{res['repeats']} interleaved calls in one process (`python -m experiments.bench.ablate`).\n\n"
            "Wall time per run-step; XLA:CPU spreads a one-device batch's large kernels over several cores "
            "(`cores used` = process CPU time / wall time).\n\n"
            "| variant | ns per run-step (wall) | share of base | cores used | max rel. diff of sum e^2 vs base |\n"
            "|---|---|---|---|---|\n")
    return head + "".join(
        f"| {_describe(r['variant'])} | {r['ns_per_run_step']:.0f} | {100 * r['share_of_base']:.0f} % "
        f"| {r['cores_used']:.2f} | {r['max_rel_diff_sum_e2_vs_base']:.1e} |\n" for r in res["rows"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench.ablate", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--swept-nu", action="store_true", help="a different nu per run (general power)")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument("--dtype", default="float64", choices=("float64", "float32"))
    ap.add_argument("--all-metrics", action="store_true",
                    help="each run returns every metric and its status, as a sweep point does")
    ap.add_argument("--map-batch", type=int, nargs="+", default=[0],
                    help="lax.map over vmapped groups of this many runs (the sweep runner's structure on CPU, "
                         "e.g. 32); 0 (default): one vmap over all runs; several sizes: every variant with "
                         "each, timed interleaved (a same-process A/B of the group size)")
    ap.add_argument("--out", default="experiments/bench/results", help="folder for ablate.json / ablate.md")
    a = ap.parse_args(argv)
    if a.n < 1 or a.steps < 1 or a.repeats < 1 or min(a.map_batch) < 0:
        ap.error("--n, --steps and --repeats must be >= 1, --map-batch >= 0")
    from jaxforce._xla.flags import apply

    apply()
    import jax

    jax.config.update("jax_enable_x64", a.dtype == "float64")
    res = run(a.n, a.steps, a.repeats, a.swept_nu, ["base"] + [v for v in a.variants if v != "base"],
              a.map_batch[0] if len(a.map_batch) == 1 else tuple(a.map_batch), a.all_metrics)
    md = markdown(res)
    print(md)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    groups = "_".join(str(m) for m in a.map_batch)
    stem = (("ablate_swept_nu" if a.swept_nu else "ablate") + (f"_groups_{groups}" if a.map_batch != [0] else "")
            + ("_all_metrics" if a.all_metrics else "") + ("_float32" if a.dtype == "float32" else ""))
    from jaxforce.io import atomic_write_text

    atomic_write_text(out / f"{stem}.json", json.dumps(res, indent=2))
    atomic_write_text(out / f"{stem}.md", md)
    print(f"wrote {out / stem}.json and .md")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
