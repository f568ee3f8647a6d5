"""Sweep throughput on an accelerator: 10^5 - 10^6 runs of 5 s, float32 (not run in CI).

Usage (on a machine with a GPU and a CUDA-enabled jaxlib)::

    python experiments/gpu_sweep.py                     # N = 1e5 and 1e6, chunk 65536
    python experiments/gpu_sweep.py --n 100000 --chunk-size 131072 --out runs/gpu_sweep

Prints the device name, compile time, evaluation time and simulations per
second for each N, and writes ``gpu_sweep.json``. Uses the public API only.
A 10^6-point sweep is written chunk by chunk, so an interrupted run resumes
(pass the same ``--out``).
"""

from __future__ import annotations

import json
import time


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded  # bad input: one line, exit code 2

    return guarded("python -m experiments.gpu_sweep", lambda: _main(argv))


def _main(argv) -> int:
    from jaxforce.validation import Parser  # usage errors in one line, exit code 2
    ap = Parser(prog="python -m experiments.gpu_sweep", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, action="append", default=None, help="points (repeat; default 1e5 and 1e6)")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--chunk-size", type=int, default=65536)
    ap.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    ap.add_argument("--controller", default="proposed")
    ap.add_argument("--out", default="runs/gpu_sweep")
    ap.add_argument("--keep-chunks", action="store_true", help="write chunk files (resumable) for the largest N")
    a = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", a.dtype == "float64")
    import jaxforce as jf
    from jaxforce.io import atomic_write_text, ensure_writable_dir

    sizes = a.n or [100_000, 1_000_000]
    for flag, v in (("--n", min(sizes)), ("--chunk-size", a.chunk_size)):
        if v < 1:
            raise jf.ParameterError(f"{flag} = {v}; allowed: an integer >= 1")
    out = ensure_writable_dir(a.out)
    plans = {n: jf.plan_sweep(_config(jf, a, n)) for n in sizes}  # every size checked before one compiles
    devs = jax.devices()
    print(f"devices: {[f'{d.platform}:{d.id} {d.device_kind}' for d in devs]}  (jax {jax.__version__})", flush=True)
    if devs[0].platform == "cpu":
        print("warning: no accelerator found; this measures the CPU")
    rows = []
    for n, p in plans.items():
        t0 = time.perf_counter()
        r = jf.run_sweep(p, out / f"n{n}" if (a.keep_chunks and n == max(sizes)) else None, progress=True)
        wall = time.perf_counter() - t0
        s = r.summary[a.controller]
        row = {
            "n": n, "dtype": a.dtype, "device": devs[0].device_kind, "n_devices": len(devs),
            "chunk_size": p.chunk_size, "n_steps": p.n_steps, "compile_s": r.compile_s, "run_s": r.run_s,
            "wall_s": wall, "sims_per_s": r.throughput, "steps_per_s": r.throughput * p.n_steps,
            "n_failed": s["n_failed"], "compiled_memory": r.memory, "notes": list(p.notes),
        }
        rows.append(row)
        print(
            f"N={n:>8}  {devs[0].device_kind}  chunk {p.chunk_size}  compile {r.compile_s:6.1f} s  "
            f"run {r.run_s:8.1f} s  {r.throughput:10.0f} sims/s  ({row['steps_per_s'] / 1e9:.2f} G control steps/s)  "
            f"failed {s['n_failed']}",
            flush=True,
        )
    atomic_write_text(out / "gpu_sweep.json", json.dumps({"devices": [str(d) for d in devs], "rows": rows}, indent=2))
    print(f"wrote {out / 'gpu_sweep.json'}")
    return 0


def _config(jf, a, n: int):
    """The sweep of ``n`` LHS points over stiffness, exponent, plant damping and sensor noise."""
    return jf.SweepConfig(
        controllers=(a.controller,),
        duration=a.duration,
        sampler="lhs",
        n_samples=n,
        ranges=(
            jf.Range("membrane.lam", 5e3, 1e5, log=True),
            jf.Range("membrane.nu", 1.2, 1.9),
            jf.Range("params.b_nominal", 0.15, 0.3),
            jf.Range("sensors.force_noise", 0.0, 2e-3),
        ),
        chunk_size=min(a.chunk_size, n),
        dtype=a.dtype,
    )


if __name__ == "__main__":
    raise SystemExit(main())
