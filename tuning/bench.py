"""Benchmark: cost of one gradient of the tuning objective relative to one forward pass of the same batch.

    python -m tuning.bench [--config tuning/configs/robust_membranes.toml] [--repeats 7] [--out tuning/results/bench.json]

Compares reverse mode with and without ``SimOptions(checkpoint=True)`` and
forward mode (``jax.jacfwd``, one tangent per tuned scalar). After compiling
(compile time reported apart), the functions run in ``repeats`` interleaved
rounds; the ratio uses the minimum over rounds (the least disturbed time on
a shared machine) and the median is reported beside it.
"""

from __future__ import annotations

import statistics
import time


# Row names of the table; tuning.pipeline looks up the tuner's own mode by them.
FORWARD_MODE = "jacfwd (forward mode)"


def reverse_mode(checkpoint: bool) -> str:
    return f"grad reverse, checkpoint={checkpoint}"


def _compile(fn, *args):
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0


def _interleaved(fns: dict, args: tuple, repeats: int) -> dict:
    """Run every function once per round, ``repeats`` rounds: on a shared machine the load then hits
    all of them alike; the minimum over rounds is the least disturbed time."""
    import jax

    ts = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            ts[k].append(time.perf_counter() - t0)
    return ts


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded

    return guarded("python -m tuning.bench", lambda: _main(argv))


def _main(argv) -> int:
    from jaxforce.validation import Parser  # usage errors in one line, exit code 2
    ap = Parser(prog="python -m tuning.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="tuning/configs/robust_membranes.toml",
                    help="tuning config whose training batch is timed (default: the robust config)")
    ap.add_argument("--repeats", type=int, default=7, help="interleaved timing rounds, >= 1 (default 7)")
    ap.add_argument("--dtype", choices=("float32", "float64"), default=None, help="override the config's dtype")
    ap.add_argument("--out", default="tuning/results/bench.json", help="the JSON file to write (a file, not a folder)")
    args = ap.parse_args(argv)
    from jaxforce import ParameterError

    if args.repeats < 1:
        raise ParameterError(f"--repeats = {args.repeats}; allowed: an integer >= 1")
    from jaxforce._xla.flags import apply

    apply(fast=True)  # the same XLA:CPU setting as the jaxforce CLI
    from . import config

    cfg = config.load(args.config, {"dtype": args.dtype} if args.dtype else None)
    import jax

    jax.config.update("jax_enable_x64", cfg.dtype == "float64")
    import jax.numpy as jnp

    from jaxforce.io import manifest, write_json

    from .objective import build_scenarios, make_objective

    ctrl, _ = config.start_params(cfg)
    rp = config.build_reparam(cfg)
    sc, _ = build_scenarios(cfg.train)
    z = rp.init()
    b = jnp.asarray(cfg.optimizer.boundary_start, jnp.result_type(float))
    fns = {}
    for ck in (True, False):
        obj = make_objective(ctrl, rp, cfg.train, cfg.objective, checkpoint=ck)
        f = lambda z_, o=obj: o.loss(z_, sc, b)[0]
        if ck:
            fns["forward"] = jax.jit(f)
            fns[FORWARD_MODE] = jax.jit(jax.jacfwd(f))
        fns[reverse_mode(ck)] = jax.jit(jax.grad(f))
    compile_s = {k: _compile(fn, z) for k, fn in fns.items()}
    ts = _interleaved(fns, (z,), args.repeats)
    fwd, fwd_med = min(ts["forward"]), statistics.median(ts["forward"])
    table = [{"method": k, "compile_s": compile_s[k], "run_s": min(v), "run_s_median": statistics.median(v),
              "ratio_to_forward": min(v) / fwd, "ratio_median": statistics.median(v) / fwd_med}
             for k, v in ts.items()]
    grads = [t for t in table if t["method"] != "forward"]
    best = min(grads, key=lambda t: t["run_s"])
    n_scalars = config.count_scalars(z)
    res = {
        "config": cfg.name,
        "batch": sc.size,
        "steps_per_scenario": int(round(cfg.train.duration / 1e-3)),
        "tuned_scalars": n_scalars,
        "dtype": cfg.dtype,
        "rows": table,
        "best_gradient": best["method"],
        "best_ratio": best["ratio_to_forward"],
        "target_ratio": 5.0,
        "target_met": best["ratio_to_forward"] <= 5.0,
        "manifest": manifest({"config": args.config, "repeats": args.repeats}, cfg.seed),
    }
    print(f"batch {sc.size} scenarios x {res['steps_per_scenario']} steps, {n_scalars} tuned scalars, {cfg.dtype}")
    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    res["load_average_1min"] = load
    res["cpu_count"] = os.cpu_count()
    print(f"(min over {args.repeats} interleaved rounds; median in brackets; load average {load:.1f} on "
          f"{os.cpu_count()} CPUs)")
    print(f"{'method':<34} {'compile (s)':>11} {'run (s)':>9} {'x forward':>10} {'(median)':>9}")
    for t in table:
        print(f"{t['method']:<34} {t['compile_s']:>11.2f} {t['run_s']:>9.3f} {t['ratio_to_forward']:>10.2f} "
              f"{t['ratio_median']:>9.2f}")
    print(f"fastest gradient: {best['method']} at {best['ratio_to_forward']:.2f}x forward "
          f"(target <= 5x: {'met' if res['target_met'] else 'NOT met'})")
    write_json(args.out, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
