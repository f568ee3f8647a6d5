"""``jaxforce sweep``: batch robustness sweep over world and controller parameters.

Examples::

    jaxforce sweep --controllers proposed,wo_smc \\
        --grid membrane.nu=1.2:1.9:8 --grid membrane.lam=5e3:1e5:8:log --out runs/sweep-hc
    jaxforce sweep --lhs 1024 --range params.b_hat=0.1:0.4 --range plant.friction.level=0.5:3 \\
        --host-devices 2 --dtype float32 --out runs/sweep-lhs
    jaxforce sweep --config sweep.toml --out runs/sweep    # flags override the file
    jaxforce sweep --list-params
    jaxforce sweep --bench                                 # throughput and scaling benchmark
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

DEFAULT_OUT = "runs/sweep"  # the sweep's output folder when --out is not given


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, help="TOML sweep configuration (see docs/sweeps.md); flags override it")
    p.add_argument("--controllers", default=None, metavar="A,B",
                   help="comma-separated controllers, each run over the whole design (default proposed)")
    p.add_argument("--controller", action="append", dest="controller", default=None, metavar="NAME",
                   help="one controller, as in `jaxforce simulate` (repeatable; added to --controllers)")
    p.add_argument("--params", action="append", dest="params_files", default=None, metavar="[NAME=]FILE",
                   help="parameter file (JSON/TOML) for the controller it names (repeatable); NAME= insists "
                        "on that controller")
    p.add_argument("--world", default=None, help="world preset: default, ideal, harsh")
    p.add_argument("--membrane", default=None,
                   help="single_layer, two_layer, or a JSON/TOML file with lam, gamma, nu (as `jaxforce simulate`)")
    p.add_argument("--freq", type=float, default=None, help="reference frequency, Hz (default 0.5)")
    p.add_argument("--peak", type=float, default=None, help="reference peak, N (default 0.2)")
    p.add_argument("--offset", "--preload", dest="offset", type=float, default=None,
                   help="reference offset (preload) F_pre, N")
    p.add_argument("--duration", type=float, default=None, help="simulated time per run, s (default 5)")
    p.add_argument("--x0", type=float, default=None, help="initial position, m")
    p.add_argument("--grid", action="append", default=None, metavar="PATH=LO:HI:N[:log] | PATH=V1,V2,..",
                   help="grid axis (repeat; the design is their product)")
    p.add_argument("--range", action="append", dest="ranges", default=None, metavar="PATH=LO:HI[:log]",
                   help="sampled axis for --random / --lhs (repeat)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--random", type=int, default=None, metavar="N", help="N uniform random samples over the ranges")
    g.add_argument("--lhs", type=int, default=None, metavar="N", help="N Latin-hypercube samples over the ranges")
    p.add_argument("--seed", type=int, default=None, help="noise seed of every point and sampler seed (default 0)")
    p.add_argument("--chunk-size", type=int, default=None, help="points per chunk (default 1024)")
    p.add_argument("--memory-limit", type=float, default=None,
                   help="bytes a chunk may use (default: half the free host memory on CPU, 80 %% of a GPU's)")
    p.add_argument("--refuse-large", action="store_true", help="refuse a chunk that does not fit memory instead of shrinking it")
    p.add_argument("--dtype", choices=("float64", "float32"), default=None, help="default float64")
    p.add_argument("--host-devices", type=int, default=None, metavar="N",
                   help="split the CPU into N XLA host devices (sets XLA_FLAGS before JAX starts; "
                        "default: one per usable core, unless XLA_FLAGS already sets a count)")
    p.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() first (multi-host; see docs/sweeps.md)")
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="with --distributed outside Slurm/Open MPI: the coordinator address (process 0)")
    p.add_argument("--num-processes", type=int, default=None, help="with --coordinator: number of processes")
    p.add_argument("--process-id", type=int, default=None, help="with --coordinator: this process's index")
    p.add_argument("--force-limit", type=float, default=None, help="|F| above this (N) marks a run diverged (default 50)")
    p.add_argument("--status", action="append", dest="status", default=None, metavar="KEY=VALUE",
                   help="status threshold (repeatable; a jaxforce.StatusThresholds field, e.g. cycle_band=0.05, "
                        "saturation_share=0.2; see docs/statuses.md); replaces that field of the config's [status]")
    p.add_argument("--metric", default=None, help="pass criterion metric, passed when <= --threshold (default "
                   "maxae; one where lower is better: rmse, mae, maxae, maxae_pct, effort_nn, effort_s, tv_u, max_F)")
    p.add_argument("--threshold", type=float, default=None, help="pass if metric <= threshold (default 0.02 N = 10 %% of 0.2 N)")
    p.add_argument("--cvar-alpha", type=float, default=None, help="CVaR level (default 0.9: mean of the worst 10 %%)")
    p.add_argument("--heatmap", default=None, metavar="X,Y", help="heatmap axes (default: the first two axes)")
    p.add_argument("--heatmap-metric", default=None, help="metric shown in the plot (default: --metric)")
    p.add_argument("--format", dest="formats", default=None, metavar="png,pdf,svg",
                   help="plot file formats, comma-separated (default png)")
    p.add_argument("--dpi", type=int, default=None, help="resolution of raster plots (default 150)")
    p.add_argument("--json", action="store_true",
                   help="print a machine-readable summary (JSON) on stdout; the human summary goes to stderr")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    r = p.add_mutually_exclusive_group()
    r.add_argument("--resume", dest="resume", action="store_const", const=True,
                   help="continue the sweep in --out (same config only); an error when there is nothing to resume "
                        "(default: continue when there is one, else start)")
    r.add_argument("--no-resume", dest="resume", action="store_const", const=False,
                   help="recompute the chunks already in --out (same config only)")
    p.set_defaults(resume="auto")
    p.add_argument("--force", action="store_true",
                   help="overwrite an output folder that holds another run (its recorded files are deleted first)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.add_argument("--list-params", action="store_true", help="print the sweepable parameter paths and exit")
    p.add_argument("--bench", action="store_true", help="run the throughput / scaling benchmark (python -m jaxforce.sweep.bench)")
    p.add_argument("--bench-quick", action="store_true", help="with --bench: a short version (1 s runs, N up to 1024)")


def _start_jax(args: argparse.Namespace, dtype: str):
    """Device count, distribution and precision must be fixed before JAX starts its backend."""
    import jax

    if args.distributed:
        from ..validation import ParameterError

        try:
            jax.distributed.initialize(
                coordinator_address=args.coordinator, num_processes=args.num_processes, process_id=args.process_id
            )
        except (ValueError, RuntimeError) as exc:  # no cluster found to join: bad input, said in one line
            raise ParameterError(
                f"--distributed: jax.distributed.initialize() could not start ({' '.join(str(exc).split())}); "
                "outside Slurm or Open MPI give --coordinator HOST:PORT --num-processes N --process-id I "
                "(docs/sweeps.md)") from None
    jax.config.update("jax_enable_x64", dtype == "float64")
    return jax


def _controllers(args: argparse.Namespace) -> tuple[str, ...] | None:
    from ..validation import ParameterError

    items = [c.strip() for c in args.controllers.split(",")] if args.controllers is not None else []
    if args.controllers is not None and "" in items:
        raise ParameterError(f"--controllers = {args.controllers!r} has an empty name; allowed: comma-separated "
                             "names, e.g. --controllers proposed,pid_dob")
    names = items + list(args.controller or [])
    return tuple(dict.fromkeys(names)) or None


def _overrides(args: argparse.Namespace, sweep) -> dict:
    """SweepConfig fields from the flags (``None``: not given, the config file or the default applies)."""
    from ..analysis.status import parse_items

    ov = {
        "controllers": _controllers(args),
        "world": args.world, "membrane": args.membrane, "freq": args.freq, "peak": args.peak,
        "offset": args.offset, "duration": args.duration, "x0": args.x0, "seed": args.seed,
        "chunk_size": args.chunk_size, "memory_limit": args.memory_limit, "dtype": args.dtype,
        "force_limit": args.force_limit, "metric": args.metric, "threshold": args.threshold,
        "cvar_alpha": args.cvar_alpha, "heatmap_metric": args.heatmap_metric, "dpi": args.dpi,
        "too_large": "refuse" if args.refuse_large else None,
        "grid": tuple(sweep.parse_axis(g) for g in args.grid) if args.grid else None,
        "ranges": tuple(sweep.parse_range(r) for r in args.ranges) if args.ranges else None,
        "heatmap": tuple(h.strip() for h in args.heatmap.split(",")) if args.heatmap else None,
        "formats": tuple(f.strip().lower() for f in args.formats.split(",")) if args.formats is not None else None,
        "params_files": sweep.params_files_from_paths(args.params_files) if args.params_files else None,
        "status": parse_items(args.status) if args.status else None,
    }
    if args.random is not None or args.lhs is not None:
        ov["sampler"] = "random" if args.random is not None else "lhs"
        ov["n_samples"] = args.random if args.random is not None else args.lhs
    if args.params_files and not ov["controllers"] and not args.config:
        ov["controllers"] = tuple(name for name, _ in ov["params_files"])
    return ov


# The sweep's design and run flags, none of which the benchmark reads (argparse dest names).
BENCH_IGNORES = ("config", "controllers", "controller", "params_files", "world", "membrane", "freq", "peak", "offset",
                 "duration", "x0", "grid", "ranges", "random", "lhs", "seed", "chunk_size", "memory_limit",
                 "refuse_large", "dtype", "host_devices", "distributed", "force_limit", "status", "metric",
                 "threshold", "cvar_alpha", "heatmap", "heatmap_metric", "formats", "dpi", "json", "resume", "force")
# (--resume's unset value is "auto"; --no-resume is False and so passes unnoticed: it has nothing to skip)


def check_flags(args: argparse.Namespace) -> None:
    """Flag ranges and combinations that no config field checks (ParameterError, before JAX starts)."""
    from ..validation import ParameterError

    dist = [f for f, v in (("--coordinator", args.coordinator), ("--num-processes", args.num_processes),
                           ("--process-id", args.process_id)) if v is not None]
    if dist and not args.distributed:
        raise ParameterError(f"{', '.join(dist)} {'applies' if len(dist) == 1 else 'apply'} only with --distributed; "
                             "add --distributed or drop them")
    if args.num_processes is not None and args.num_processes < 1:
        raise ParameterError(f"--num-processes = {args.num_processes} is outside the allowed range: an integer >= 1")
    if args.process_id is not None and not 0 <= args.process_id < (args.num_processes or 2**31):
        raise ParameterError(f"--process-id = {args.process_id} is outside the allowed range [0, --num-processes - 1]")
    if args.bench_quick and not args.bench:
        raise ParameterError("--bench-quick only applies with --bench; add --bench or drop it")
    if args.bench:  # the benchmark has its own design; a sweep flag given with it would be ignored
        ignored = [f"--{dest.replace('_', '-')}" for dest in BENCH_IGNORES
                   if getattr(args, dest, None) not in (None, False, [], "auto")]  # "auto": --resume unset
        if ignored:
            raise ParameterError(f"--bench runs the throughput benchmark alone (python -m jaxforce.sweep.bench); "
                                 f"{', '.join(ignored)} would be ignored; allowed with it: --bench-quick, --out")


def run(args: argparse.Namespace) -> int:
    from ..validation import ParameterError

    check_flags(args)
    if args.bench:
        from ..sweep import bench as sweep_bench

        out = [] if args.out == DEFAULT_OUT else ["--out", args.out]  # unset: the benchmark's own default folder
        return sweep_bench.main((["--quick"] if args.bench_quick else []) + out)
    if args.host_devices is not None and not 1 <= args.host_devices <= 4096:
        raise ParameterError(f"--host-devices = {args.host_devices} is outside the allowed range [1, 4096]")
    from .._xla.flags import apply, usable_cores

    n_dev = args.host_devices
    if n_dev is None and "--xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        n_dev = usable_cores()  # one host device per core: the work is split over all of them
    if n_dev and n_dev > 1 and not apply(n_devices=n_dev) and args.host_devices:
        print("jaxforce sweep: warning: JAX already started; --host-devices has no effect", file=sys.stderr)
    import jaxforce.sweep as sweep

    if args.list_params:
        from ..controllers import controller

        for n in _controllers(args) or ("proposed",):
            print(f"# {n}")
            print("\n".join(sweep.sweepable(controller(n).default_params())))
        return 0
    ov = _overrides(args, sweep)
    cfg = sweep.load_config(args.config, **ov) if args.config else sweep.config_from_dict({}, **ov)
    jax = _start_jax(args, cfg.dtype)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sweep.SweepWarning)  # printed below from the plan's notes
        p = sweep.plan(cfg)
    rd = None
    if jax.process_index() == 0:  # the writing process applies the run-folder policy, before anything compiles
        from ..rundir import prepare
        from ..sweep.run import run_record

        rd = prepare(args.out, run_record(p), command="sweep", force=args.force, resume=args.resume)
    err = sys.stderr
    for note in p.notes:
        print(f"jaxforce sweep: {'' if note.startswith('WARNING') else 'note: '}{note}", file=err)
    print(
        f"sweep: {p.design.n} points x {len(p.controllers)} controller(s), {p.n_steps} steps each, "
        f"chunks of {p.chunk_size} over {p.n_devices} device(s) {[str(d) for d in jax.devices()]}, {cfg.dtype}",
        file=err,
    )
    r = sweep.run_sweep(p, rd if rd is not None else args.out, resume=args.resume is not False,
                        progress=args.progress)
    if jax.process_index() != 0:  # process 0 writes the files and reports
        return 0
    human = sys.stderr if args.json else sys.stdout
    print(sweep.format_summary(r.summary), file=human)
    rate = f" ({r.throughput:.0f} simulations/s)" if r.n_computed and math.isfinite(r.throughput) else ""
    print(f"\n{r.n_computed} chunk(s) computed, {r.n_reused} reused; compile {r.compile_s:.1f} s, "
          f"run {r.run_s:.1f} s{rate}", file=human)
    print("wrote " + ", ".join(str(f) for f in r.files), file=human)
    for name, s in r.summary.items():
        if s["n_failed"]:
            print(f"note: {name}: {s['n_failed']} point(s) not ok ({', '.join(f'{k} {v}' for k, v in s['status'].items() if v and k != 'ok')}); "
                  "see points.csv (status, status_step, reason)", file=err)
    if args.json:
        print(json.dumps(sweep.result_json(r), allow_nan=False))
    return 0
