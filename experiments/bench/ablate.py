"""What each switch of a batched run costs: same-process A/B timings, with explicit options only.

    python -m experiments.bench.ablate                          # N = 2048, 200 steps, every variant
    python -m experiments.bench.ablate --swept-nu --n 1024 --steps 500
    python -m experiments.bench.ablate --variants base hints_off group_64 --repeats 15

Every variant is the base batch (``jaxforce.batch.vmap_runs`` over N runs of
the proposed controller, nu fixed at 1.5 or swept) with one option changed,
through the library's own arguments, never by patching its code:

* ``hints_off``: ``vmap_runs(..., hints=False)`` (the XLA:CPU layout hints of
  :mod:`jaxforce._xla.hints`; same values);
* ``one_vmap``, ``group_16``, ``group_64``: ``vmap_runs(..., group=...)``
  (0: one plain vmap; the base is :data:`jaxforce.batch.CPU_GROUP`);
* ``nu_swept`` / ``nu_fixed``: a different Hunt-Crossley exponent per run
  (the general power) or the fixed 1.5 (the exact ``x sqrt(x)``), whichever
  the base is not;
* ``substeps_5``: ``World(substeps=5)`` instead of 10 (another model: only its time matters);
* ``float32``, ``vector_width_256``, ``vector_width_xla``: process-wide settings
  (``jax_enable_x64`` off; ``--xla_cpu_prefer_vector_width`` 256 or XLA's own
  default), each measured in its own worker process with ``XLA_FLAGS`` set
  before JAX starts, as ``experiments/bench`` does (``float32`` also draws its own
  noise samples, so its sums differ from the base's beyond rounding).

Variants sharing a process are compiled there and timed interleaved, call by
call, so that machine load affects them alike; rows from different processes
are not interleaved (the report says which process each row ran in). Each row
carries a fingerprint of the program it timed (the optimised HLO, the dtype
and the process's XLA flags), so two variants that silently ran the same
program show up (``tests/experiments/test_ablate.py`` checks).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

@dataclasses.dataclass(frozen=True)
class Options:
    """One variant's settings (each an argument of the library or of the worker process)."""

    group: int | None = None  # vmap_runs(group=): None = jaxforce.batch.CPU_GROUP, 0 = one vmap
    hints: bool | str = "auto"  # vmap_runs(hints=): "auto" = on for groups of at most MAX_GROUP runs
    swept_nu: bool = False
    substeps: int = 10
    dtype: str = "float64"  # process-wide
    vector_width: int | None = None  # process-wide: None = the entry points' choice, 0 = XLA's default

    def process(self) -> str:
        vw = "auto" if self.vector_width is None else ("xla" if self.vector_width == 0 else str(self.vector_width))
        return f"{self.dtype}/vw-{vw}"


# name -> (description, change to the base options)
VARIANTS: dict[str, tuple[str, dict]] = {
    "base": ("the batch runner's CPU default (groups of CPU_GROUP, hints auto: on)", {}),
    "hints_off": ("layout hints off (vmap_runs hints=False)", {"hints": False}),
    "one_vmap": ("one plain vmap over all runs (group=0; hints auto: off)", {"group": 0}),
    "group_16": ("groups of 16", {"group": 16}),
    "group_64": ("groups of 64 (hints auto: off above MAX_GROUP)", {"group": 64}),
    "nu_swept": ("a different nu per run (general power)", {"swept_nu": True}),
    "nu_fixed": ("nu fixed at 1.5 (exact x sqrt(x))", {"swept_nu": False}),
    "substeps_5": ("5 instead of 10 RK4 substeps (another model)", {"substeps": 5}),
    "float32": ("float32 (own process)", {"dtype": "float32"}),
    "vector_width_256": ("256-bit vectors (own process)", {"vector_width": 256}),
    "vector_width_xla": ("XLA's default vector width (own process)", {"vector_width": 0}),
}
# Variants that must give the base's sums to rounding (same model, other program).
SAME_MODEL = ("hints_off", "one_vmap", "group_16", "group_64", "vector_width_256", "vector_width_xla")


def resolve(names, base: Options) -> dict[str, Options]:
    """Each variant's options; a variant equal to the base (``nu_fixed`` on a fixed-nu base) is dropped."""
    out = {"base": base}
    for n in names:
        if n == "base":
            continue
        o = dataclasses.replace(base, **VARIANTS[n][1])
        if o != base:
            out[n] = o
    return out


# --------------------------------------------------------------------------- the worker (JAX side)


def _program(compiled, dtype: str) -> str:
    text = compiled.as_text() + dtype + os.environ.get("XLA_FLAGS", "")
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def measure(jobs: dict[str, Options], n: int, steps: int, repeats: int) -> dict[str, dict]:
    """Compile every job in this process, then time them interleaved; per job: times, sums, program hash."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxforce as jf
    from jaxforce.batch import CPU_GROUP, vmap_runs

    ctrl = jf.controller("proposed")
    params = ctrl.default_params()
    ref = jf.sinusoid(0.5)
    lam = jnp.linspace(1e4, 4e4, n)
    nus = jnp.linspace(1.3, 1.7, n)
    seeds = jnp.arange(n)
    fns, sums, compile_s, program = {}, {}, {}, {}
    for name, o in jobs.items():
        world = jf.world("default", substeps=o.substeps)

        def one(lam_i, nu_i, seed, o=o, world=world):
            mem = world.membrane.replace(lam=lam_i, nu=nu_i) if o.swept_nu else world.membrane.replace(lam=lam_i)
            r = jf.simulate(ctrl, params, world.replace(membrane=mem), ref, jax.random.PRNGKey(seed), n_steps=steps,
                            options=jf.SimOptions(record=False))
            return r.acc.sum_e2

        group = CPU_GROUP if o.group is None else o.group
        t0 = time.perf_counter()
        fns[name] = jax.jit(vmap_runs(one, group=group, hints=o.hints)).lower(lam, nus, seeds).compile()
        compile_s[name] = time.perf_counter() - t0
        program[name] = _program(fns[name], o.dtype)
        sums[name] = np.asarray(fns[name](lam, nus, seeds), dtype=float)
    times = {k: [] for k in fns}
    cpu = {k: 0.0 for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            jax.block_until_ready(f(lam, nus, seeds))
            times[k].append(time.perf_counter() - t0)
            cpu[k] += time.process_time() - c0
    return {k: {"times_s": times[k], "cpu_s": cpu[k], "compile_s": compile_s[k], "program": program[k],
                "sums": sums[k].tolist(), "dtype": str(jnp.result_type(float)),
                "xla_flags": os.environ.get("XLA_FLAGS", ""), "group": CPU_GROUP if jobs[k].group is None
                else jobs[k].group} for k in fns}


def _worker(spec: str) -> int:
    import jax

    d = json.loads(spec)
    jax.config.update("jax_enable_x64", d["dtype"] == "float64")
    jobs = {k: Options(**v) for k, v in d["jobs"].items()}
    print(json.dumps(measure(jobs, d["n"], d["steps"], d["repeats"])))
    return 0


# --------------------------------------------------------------------------- the orchestrator (no JAX)


def _spawn(jobs: dict[str, Options], n: int, steps: int, repeats: int) -> dict[str, dict]:
    from jaxforce._xla.flags import xla_flags

    o = next(iter(jobs.values()))
    env = dict(os.environ)
    env["XLA_FLAGS"] = xla_flags(fast=True, vector_width=o.vector_width)
    env["JAXFORCE_FAST_CPU_LOOPS"] = "1"
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    spec = json.dumps({"dtype": o.dtype, "n": n, "steps": steps, "repeats": repeats,
                       "jobs": {k: dataclasses.asdict(v) for k, v in jobs.items()}})
    proc = subprocess.run([sys.executable, "-m", "experiments.bench.ablate", "--worker", spec], capture_output=True,
                          text=True, env=env, cwd=root)
    if proc.returncode != 0:
        raise RuntimeError(f"ablate worker ({o.process()}) failed (rc {proc.returncode}):\n"
                           f"{(proc.stderr or proc.stdout)[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run(n: int, steps: int, repeats: int, base: Options = Options(), variants=tuple(VARIANTS)) -> dict:
    """Time ``variants`` against ``base``: one worker process per process-wide setting, base in the first."""
    import numpy as np

    jobs = resolve(variants, base)
    by_proc: dict[str, dict[str, Options]] = {}
    for name, o in jobs.items():
        by_proc.setdefault(o.process(), {})[name] = o
    got: dict[str, dict] = {}
    for proc, js in by_proc.items():
        for name, r in _spawn(js, n, steps, repeats).items():
            got[name] = {**r, "process": proc}
    b = got["base"]
    base_med = statistics.median(b["times_s"])
    base_sums = np.asarray(b["sums"])
    rows = []
    for name in jobs:
        r = got[name]
        med = statistics.median(r["times_s"])
        rows.append({
            "variant": name, "description": VARIANTS[name][0], "process": r["process"],
            "same_process_as_base": r["process"] == b["process"], "options": dataclasses.asdict(jobs[name]),
            "group": r["group"], "ns_per_run_step": med / (n * steps) * 1e9, "share_of_base": med / base_med,
            "min_ms": 1e3 * min(r["times_s"]), "max_ms": 1e3 * max(r["times_s"]), "compile_s": r["compile_s"],
            "cores_used": r["cpu_s"] / sum(r["times_s"]), "program": r["program"], "dtype": r["dtype"],
            "xla_flags": r["xla_flags"],
            "max_rel_diff_sum_e2_vs_base": float(np.max(np.abs(np.asarray(r["sums"]) - base_sums) / np.abs(base_sums))),
        })
    return {"n": n, "steps": steps, "repeats": repeats, "base": dataclasses.asdict(base), "rows": rows}


def markdown(res: dict) -> str:
    b = res["base"]
    head = (f"# Batched-run ablation\n\nN = {res['n']} runs x {res['steps']} steps of the proposed controller, "
            f"base: {b['dtype']}, nu {'swept' if b['swept_nu'] else 'fixed at 1.5'}, groups of "
            f"{res['rows'][0]['group']}, hints {b['hints']}; medians of {res['repeats']} calls "
            "(`python -m experiments.bench.ablate`). Rows of the base's process were timed interleaved with it; "
            "the others ran in their own process, after it.\n\n"
            "| variant | process | ns per run-step (wall) | share of base | cores used | "
            "max rel. diff of sum e^2 vs base | program |\n|---|---|---|---|---|---|---|\n")
    return head + "".join(
        f"| {r['variant']}: {r['description']} | {r['process']}{'' if r['same_process_as_base'] else ' (own)'} "
        f"| {r['ns_per_run_step']:.0f} | {100 * r['share_of_base']:.0f} % | {r['cores_used']:.2f} "
        f"| {r['max_rel_diff_sum_e2_vs_base']:.1e} | `{r['program']}` |\n" for r in res["rows"])


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded  # bad input: one line, exit code 2

    return guarded("python -m experiments.bench.ablate", lambda: _main(argv))


def _main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        return _worker(argv[1])
    from jaxforce.validation import Parser  # usage errors in one line, exit code 2
    ap = Parser(prog="python -m experiments.bench.ablate", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2048, help="runs per batch (default 2048)")
    ap.add_argument("--steps", type=int, default=200, help="control steps per run (default 200)")
    ap.add_argument("--repeats", type=int, default=7, help="timed calls per variant (default 7)")
    ap.add_argument("--swept-nu", action="store_true", help="base with a different nu per run (general power)")
    ap.add_argument("--dtype", default="float64", choices=("float64", "float32"), help="the base's dtype")
    ap.add_argument("--group", type=int, default=None, help="the base's group size (default jaxforce.batch.CPU_GROUP)")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--out", default="experiments/bench/results", help="folder for the JSON and Markdown")
    a = ap.parse_args(argv)
    for field, v, lo in (("--n", a.n, 1), ("--steps", a.steps, 1), ("--repeats", a.repeats, 1),
                         ("--group", 0 if a.group is None else a.group, 0)):
        if v < lo:
            from jaxforce import ParameterError

            raise ParameterError(f"{field} = {v} is outside the allowed range: >= {lo}")
    base = Options(group=a.group, swept_nu=a.swept_nu, dtype=a.dtype)
    res = run(a.n, a.steps, a.repeats, base, a.variants)
    md = markdown(res)
    print(md)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = "ablate" + ("_swept_nu" if a.swept_nu else "") + ("_float32" if a.dtype == "float32" else "") + (
        f"_groups_{a.group}" if a.group is not None else "")
    from jaxforce.io import atomic_write_text

    atomic_write_text(out / f"{stem}.json", json.dumps(res, indent=2))
    atomic_write_text(out / f"{stem}.md", md)
    print(f"wrote {out / stem}.json and .md")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
