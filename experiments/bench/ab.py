"""Before/after speed table of two source trees, measured in one run.

    python -m experiments.bench.ab --baseline REV [--rounds 3] [--out experiments/bench/results/ab.json] [--force]

``REV`` (a git revision) is checked out into a temporary worktree; the
current working tree is the "after". Each round runs one fresh worker
process per tree, alternating, so machine load hits both alike; the table
gives the median over rounds and the after/before ratio. The worker uses only
the public API (``jaxforce.simulate``, ``jaxforce.run_sweep``, ...), which
both trees must have. Measured:

* ``single_ms``: one 5 s closed-loop run of the proposed controller (min of 20 calls, compiled);
* ``sweep_f64`` / ``sweep_f32``: runs/s of a 2048-point LHS sweep (lam, nu, b_nominal) of 5 s runs
  on 2 host devices (evaluation time only);
* ``grad_ratio``: the reverse-mode gradient of a 1 s run's RMSE over the forward pass (min of 10 each).

The JSON carries the run's manifest. An existing ``--out`` of another baseline, round count or
metric list is refused (exit 2, before anything runs) unless ``--force``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

METRICS = {
    "single_ms": "single 5 s run, ms (lower is better)",
    "sweep_f64": "sweep float64, swept nu, runs/s",
    "sweep_f32": "sweep float32, swept nu, runs/s",
    "grad_ratio": "gradient / forward pass (lower is better)",
}


def _timed(fn, n: int) -> float:
    import jax

    jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def _worker(what: str) -> dict:
    import jaxforce as jf

    jf.xla_env.apply(n_devices=2)
    import jax

    jax.config.update("jax_enable_x64", what != "sweep_f32")
    if what == "single_ms":
        ctrl = jf.controller("proposed")
        p, w = ctrl.default_params(), jf.world("default", "single_layer")
        f = lambda: jf.simulate(ctrl, p, w, jf.sinusoid(0.5), jax.random.PRNGKey(0), duration=5.0).acc.sum_e2
        return {what: 1e3 * _timed(f, 20)}
    if what == "grad_ratio":
        ctrl = jf.controller("proposed")
        p, w = ctrl.default_params(), jf.world("default", "single_layer")
        p = jax.tree_util.tree_map(jax.numpy.asarray, p)
        opts = jf.SimOptions(record=False, checkpoint=True)
        rmse = lambda q: jf.metrics(jf.simulate(ctrl, q, w, jf.sinusoid(0.5), duration=1.0, options=opts,
                                                allow_unstable=True)).rmse
        fwd, grd = jax.jit(rmse), jax.jit(jax.grad(rmse))
        t_f, t_g = _timed(lambda: fwd(p), 10), _timed(lambda: grd(p), 10)
        return {what: t_g / t_f}
    from jaxforce import sweep as S

    cfg = jf.SweepConfig(
        controllers=("proposed",), duration=5.0, sampler="lhs", n_samples=2048,
        ranges=(S.Range("membrane.lam", 5e3, 1e5, log=True), S.Range("membrane.nu", 1.2, 1.9),
                S.Range("params.b_nominal", 0.15, 0.3)),
        dtype="float64" if what == "sweep_f64" else "float32",
    )
    r = jf.run_sweep(cfg, None, progress=False)
    return {what: r.throughput}


def _run_in(tree: Path, what: str) -> float:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["PYTHONPATH"] = str(tree)
    # This file runs as a script with the tree first on the path, so the worker imports that tree's jaxforce.
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker", what], cwd=tree, env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"worker {what} in {tree} failed:\n{proc.stderr[-3000:]}")
    return float(json.loads(proc.stdout.strip().splitlines()[-1])[what])


DEFAULT_OUT = "experiments/bench/results/ab.json"
PROG = "python -m experiments.bench.ab"


def study_of(doc: dict) -> dict:
    """What an ``ab.json`` measured: baseline commit, rounds and metrics (files with or without a manifest)."""
    return {"baseline": doc["baseline"], "rounds": doc["rounds"], "metrics": [r["metric"] for r in doc["rows"]]}


def main(argv=None) -> int:
    from jaxforce.validation import Parser  # usage errors in one line, exit code 2
    ap = Parser(prog=PROG, description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", metavar="REV",
                    help="(required) git revision of the 'before' tree, e.g. HEAD~1 or a commit hash")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds per tree, >= 1 (default 3)")
    ap.add_argument("--metrics", default=",".join(METRICS), help=f"comma list of {sorted(METRICS)} (default all)")
    ap.add_argument("--out", default=DEFAULT_OUT,
                    help=f"output JSON file (default {DEFAULT_OUT}); one of another baseline, rounds or metrics is "
                         "refused unless --force")
    ap.add_argument("--force", action="store_true", help="replace an --out file of another baseline, rounds or metrics")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        import jaxforce

        assert Path(jaxforce.__file__).resolve().is_relative_to(Path.cwd().resolve()), jaxforce.__file__
        print(json.dumps(_worker(a.worker)))
        return 0
    from jaxforce.cli.main import guarded

    return guarded(PROG, lambda: _compare(a))


def _check(a) -> tuple[str, list[str]]:
    """The baseline commit and the metrics; :class:`jaxforce.ParameterError` naming the wrong flag."""
    from jaxforce.validation import ParameterError

    if not a.baseline:
        raise ParameterError("--baseline REV is required; allowed: a git revision (e.g. HEAD~1, a commit hash)")
    wanted = [m.strip() for m in a.metrics.split(",") if m.strip()]
    bad = [m for m in wanted if m not in METRICS]
    if bad or not wanted:
        raise ParameterError(f"--metrics = {a.metrics!r}: unknown {bad}; allowed: a comma list of {sorted(METRICS)}")
    if a.rounds < 1:
        raise ParameterError(f"--rounds = {a.rounds} is outside the allowed range: an integer >= 1")
    found = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{a.baseline}^{{commit}}"], capture_output=True,
                           text=True)
    if found.returncode != 0:  # (checked here: a worker runs this file against another tree's jaxforce)
        raise ParameterError(f"--baseline = {a.baseline!r} is not a commit of this repository; allowed: a git "
                             "revision (e.g. HEAD~1, a commit hash)")
    return found.stdout.strip(), wanted


def _measure(rev: str, wanted: list[str], rounds: int) -> dict:
    """``{metric: {"before": [...], "after": [...]}}``: ``rounds`` alternating rounds, the commit ``rev``
    checked out into a temporary worktree against the current working tree."""
    here = Path.cwd()
    with tempfile.TemporaryDirectory() as tmp:
        before = Path(tmp) / "before"
        subprocess.run(["git", "worktree", "add", "--detach", str(before), rev], check=True, capture_output=True)
        try:
            runs = {m: {"before": [], "after": []} for m in wanted}
            for r in range(rounds):
                for m in wanted:
                    for side, tree in (("before", before), ("after", here)) if r % 2 == 0 else \
                            (("after", here), ("before", before)):
                        runs[m][side].append(_run_in(tree, m))
                print(f"round {r + 1}/{rounds} done", file=sys.stderr)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(before)], capture_output=True)
    return runs


def _compare(a) -> int:
    from jaxforce.io import ensure_writable_dir, manifest, write_json
    from jaxforce.rundir import check_same_study

    rev, wanted = _check(a)
    config = {"baseline": rev, "rounds": a.rounds, "metrics": wanted}
    if Path(a.out).exists() and not a.force:
        check_same_study(Path(a.out), study_of, config, "before/after table")
    ensure_writable_dir(Path(a.out).parent)
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    runs = _measure(rev, wanted, a.rounds)
    rows = []
    print(f"{'metric':44s} {'before':>10s} {'after':>10s} {'after/before':>13s}")
    for m in wanted:
        b, f = statistics.median(runs[m]["before"]), statistics.median(runs[m]["after"])
        rows.append({"metric": m, "label": METRICS[m], "before": b, "after": f, "ratio": f / b, "runs": runs[m]})
        print(f"{METRICS[m]:44s} {b:10.3f} {f:10.3f} {f / b:13.3f}")
    out = {"baseline": rev, "after": f"{head} + working tree", "rounds": a.rounds, "rows": rows,
           "loadavg": os.getloadavg(), "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
           "manifest": manifest(config, seed=None)}
    write_json(a.out, out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
