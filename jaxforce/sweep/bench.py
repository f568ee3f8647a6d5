"""Sweep throughput and scaling benchmark: ``python -m jaxforce.sweep.bench`` (or ``jaxforce sweep --bench``).

Every measurement runs in a fresh subprocess (so that the XLA host-device
count can be set before JAX starts and the peak resident memory, ``ru_maxrss``,
belongs to that sweep alone). Reported per run: points, dtype, devices, chunk
size, compile time, evaluation time, simulations per second (evaluation time
only; compile excluded), peak RSS.

1. *targets*: a 4096-point Latin-hypercube sweep (membrane ``lam``, ``nu``,
   nominal ``b_hat``) of 5 s runs of the proposed controller, float64 and
   float32, on the host devices given (default 2), plus float64 on 1 device,
   and the same with ``nu = 1.5`` fixed (``a_hc`` swept instead); each
   configuration ``--repeats`` times (default 3), interleaved round-robin so
   that machine load affects them alike, reporting the median run;
   on a CPU with AVX-512, also the two float64 sweeps with XLA's default
   vector width, and the per-round ratio of the wide-vector preference
   (``jaxforce.xla_env``) to it;
2. *scaling*: N = 1, 4, 16, ..., 16384 at float64: time and peak RSS, which
   must stay flat once N exceeds the chunk size.

Writes ``sweep_bench.json`` (all rows plus the machine) into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

from .._xla.flags import cpu_has_avx512, preferred_vector_width


def _worker(a: argparse.Namespace) -> dict:
    from .._xla.flags import apply

    apply(n_devices=a.host_devices or 1, vector_width=a.vector_width)
    import resource

    import jax

    jax.config.update("jax_enable_x64", a.dtype == "float64")
    import jaxforce.sweep as S

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    cfg = S.SweepConfig(
        controllers=(a.controller,),
        duration=a.duration,
        sampler="lhs",
        n_samples=a.n,
        ranges=(
            S.Range("membrane.lam", 5e3, 1e5, log=True),
            S.Range("membrane.a_hc", 5.0, 100.0, log=True) if a.fixed_nu else S.Range("membrane.nu", 1.2, 1.9),
            S.Range("params.b_nominal", 0.15, 0.3),
        ),
        chunk_size=a.chunk_size,
        dtype=a.dtype,
    )
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    r = S.run_sweep(cfg, None, progress=False)
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    s = r.summary[next(iter(r.summary))]
    return {
        "n": a.n,
        "dtype": a.dtype,
        "design": "lam, a_hc, b_nominal (nu = 1.5 fixed)" if a.fixed_nu else "lam, nu, b_nominal",
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "vector_width": preferred_vector_width() or "XLA default",
        "duration_s": a.duration,
        "n_steps": r.plan.n_steps,
        "devices": len(jax.devices()),
        "platform": jax.devices()[0].platform,
        "device_kind": jax.devices()[0].device_kind,
        "chunk_size": r.plan.chunk_size,
        "compile_s": round(r.compile_s, 3),
        "run_s": round(r.run_s, 3),
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),  # user + sys over compile and run: > wall when several cores work
        "loadavg": os.getloadavg(),
        "sims_per_s": round(r.throughput, 1),
        "steps_per_s": round(r.throughput * r.plan.n_steps, 0),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "rss_after_import_mb": round(rss0 / 1024, 1),
        "n_failed": s["n_failed"],  # not ok (diverged or diagnosed)
        "n_diverged": s["n_diverged"],
        "mean_maxae": s["stats"]["maxae"]["mean"],
    }


def _width_label(width: int | None) -> str:
    return "auto" if width is None else ("XLA default" if width == 0 else str(width))


def _spawn(n: int, dtype: str, devices: int, duration: float, chunk: int, controller: str, fixed_nu: bool = False,
           vector_width: int | None = None) -> dict:
    cmd = [
        sys.executable, "-m", "jaxforce.sweep.bench", "--worker", "--n", str(n), "--dtype", dtype,
        "--host-devices", str(devices), "--duration", str(duration), "--chunk-size", str(chunk),
        "--controller", controller,
    ]
    if fixed_nu:
        cmd.append("--fixed-nu")
    if vector_width is not None:
        cmd += ["--vector-width", str(vector_width)]
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        return {"n": n, "dtype": dtype, "devices": devices, "error": proc.stderr[-2000:]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _nu_label(fixed: bool, vector_width: int | None = None) -> str:
    label = "  (nu = 1.5 fixed)" if fixed else "  (nu swept)"
    return label if vector_width is None else label[:-1] + f"; vector width: {_width_label(vector_width)})"


def _lower_median(items: list, key=None):
    """The middle item of ``items`` sorted by ``key`` (the lower one of the two middle items for an even count)."""
    return sorted(items, key=key)[(len(items) - 1) // 2]


def _median_run(runs: list[dict]) -> dict:
    """The run with the median throughput (all its fields), plus every run's throughput."""
    good = [r for r in runs if "sims_per_s" in r]
    if not good:
        return runs[-1]
    med = dict(_lower_median(good, key=lambda r: r["sims_per_s"]))
    rates = [r["sims_per_s"] for r in runs if "sims_per_s" in r]
    med.update(sims_per_s_runs=rates, sims_per_s_min=min(rates), sims_per_s_max=max(rates),
               n_runs=len(runs), n_failed_runs=len(runs) - len(good))
    return med


def _width_ratios(configs: list[tuple], runs: list[list[dict]]) -> list[dict]:
    """Per-round throughput ratio of each auto-width configuration to its XLA-default-width twin."""
    out = []
    for i, (dtype, dev, fixed, width) in enumerate(configs):
        if width != 0:
            continue
        j = configs.index((dtype, dev, fixed, None))
        pairs = [(a["sims_per_s"], b["sims_per_s"]) for a, b in zip(runs[j], runs[i])
                 if "sims_per_s" in a and "sims_per_s" in b]
        if pairs:
            rounds = sorted(x / y for x, y in pairs)
            out.append({"dtype": dtype, "devices": dev, "design": _nu_label(fixed).strip(" ()"),
                        "auto": runs[j][0].get("vector_width", "?"),
                        "rounds": rounds, "median": _lower_median(rounds)})
    return out


def _machine() -> dict:
    info = {"platform": platform.platform(), "python": sys.version.split()[0], "cpu_count": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover
        pass
    try:
        info["loadavg_start"] = os.getloadavg()
    except OSError:  # pragma: no cover
        pass
    return info


def _row(r: dict) -> str:
    if "error" in r:
        return f"{r['n']:>7} {r['dtype']:>8} {r['devices']:>4}  ERROR: {r['error'].splitlines()[-1] if r['error'] else ''}"
    return (
        f"{r['n']:>7} {r['dtype']:>8} {r['devices']:>4} {r['chunk_size']:>6} {r['compile_s']:>8.1f} "
        f"{r['run_s']:>8.2f} {r['sims_per_s']:>9.1f} {r['steps_per_s'] / 1e6:>8.2f} {r['peak_rss_mb']:>8.0f} {r['n_failed']:>6}"
    )


HEADER = (
    f"{'N':>7} {'dtype':>8} {'dev':>4} {'chunk':>6} {'compile':>8} {'run s':>8} {'sims/s':>9} {'Msteps/s':>8} "
    f"{'RSS MB':>8} {'failed':>6}"
)


def main(argv: list[str] | None = None) -> int:
    from ..validation import guarded  # bad input: one line, exit code 2

    return guarded("python -m jaxforce.sweep.bench", lambda: _main(argv))


def _main(argv: list[str] | None = None) -> int:
    from ..validation import Parser  # usage errors in one line, exit code 2
    ap = Parser(prog="python -m jaxforce.sweep.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--dtype", default="float64", choices=("float64", "float32"))
    ap.add_argument("--host-devices", type=int, default=2, help="XLA host devices (default 2: the target machine)")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--chunk-size", type=int, default=1024)
    ap.add_argument("--controller", default="proposed")
    ap.add_argument("--fixed-nu", action="store_true", help="worker: sweep a_hc instead of nu (nu = 1.5 fixed)")
    ap.add_argument("--vector-width", type=int, default=None, choices=(0, 128, 256, 512),
                    help="worker: XLA:CPU's preferred vector width (default: auto, see jaxforce.xla_env; 0: XLA's own)")
    ap.add_argument("--quick", action="store_true", help="1 s runs and N up to 1024 (a smoke test of the benchmark)")
    ap.add_argument("--sizes", default=None, help="comma-separated N for the scaling table")
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs of each target configuration, interleaved round-robin; the median is reported")
    ap.add_argument("--skip-targets", action="store_true")
    ap.add_argument("--skip-scaling", action="store_true")
    ap.add_argument("--out", default="runs/sweep_bench")
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(_worker(a)))
        return 0
    if a.repeats < 1 and not a.skip_targets:
        ap.error(f"--repeats must be >= 1; got {a.repeats}")
    from ..io import ensure_writable_dir

    out = ensure_writable_dir(a.out)  # before anything is measured
    dur = 1.0 if a.quick else a.duration
    n_target = min(a.n, 1024) if a.quick else a.n
    sizes = [int(s) for s in a.sizes.split(",")] if a.sizes else (
        [1, 16, 256, 1024] if a.quick else [1, 4, 16, 64, 256, 1024, 4096, 16384]
    )
    report = {"machine": _machine(), "targets": [], "scaling": []}
    print(f"machine: {report['machine']}")
    if not a.skip_targets:
        configs = [
            ("float64", a.host_devices, False, None), ("float32", a.host_devices, False, None),
            ("float64", 1, False, None), ("float64", a.host_devices, True, None), ("float32", a.host_devices, True, None),
        ]
        if cpu_has_avx512():  # the same float64 sweeps with XLA's default vector width, for the same-run ratio
            configs += [("float64", a.host_devices, False, 0), ("float64", a.host_devices, True, 0)]
        print(f"\ntargets: {n_target} points of {dur:g} s runs ({a.controller}), chunk {a.chunk_size}, "
              f"{a.repeats} interleaved round(s)")
        runs = [[] for _ in configs]
        for k in range(a.repeats):
            print(f"round {k + 1}\n{HEADER}")
            for i, (dtype, dev, fixed, width) in enumerate(configs):
                r = _spawn(n_target, dtype, dev, dur, a.chunk_size, a.controller, fixed, width)
                runs[i].append(r)
                print(_row(r) + _nu_label(fixed, width), flush=True)
        print(f"\nmedian over {a.repeats} round(s)\n{HEADER}")
        for i, (dtype, dev, fixed, width) in enumerate(configs):
            report["targets"].append(_median_run(runs[i]))
            print(_row(report["targets"][-1]) + _nu_label(fixed, width), flush=True)
        for t, (_, _, _, width) in zip(report["targets"], configs):
            if t.get("devices") == a.host_devices and "sims_per_s" in t and width is None:
                goal = 800 if t["dtype"] == "float64" else 2000
                ok = "met" if t["sims_per_s"] >= goal else "not met"
                print(f"target {t['dtype']}, {t['design']}: median {t['sims_per_s']:.0f} sims/s "
                      f"(runs {t['sims_per_s_min']:.0f}-{t['sims_per_s_max']:.0f}; >= {goal}: {ok})")
        report["vector_width_ratio"] = _width_ratios(configs, runs)
        for r in report["vector_width_ratio"]:
            print(f"wide vectors ({r['auto']}) / XLA's default width, float64, {r['design']}: median of per-round "
                  f"ratios {r['median']:.2f} (rounds {', '.join(f'{x:.2f}' for x in r['rounds'])})")
    if not a.skip_scaling:
        print(f"\nscaling: float64, {a.host_devices} devices, {dur:g} s runs, chunk {a.chunk_size}")
        print(HEADER)
    for n in [] if a.skip_scaling else sizes:
        r = _spawn(n, "float64", a.host_devices, dur, a.chunk_size, a.controller)
        report["scaling"].append(r)
        print(_row(r), flush=True)
    try:
        report["machine"]["loadavg_end"] = os.getloadavg()
    except OSError:  # pragma: no cover
        pass
    from ..io import atomic_write_text

    atomic_write_text(out / "sweep_bench.json", json.dumps(report, indent=2))
    print(f"\nwrote {out / 'sweep_bench.json'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
