"""``jaxforce bench``: jaxforce against the numba reference; writes JSON and a Markdown table.

First checks that jaxforce and an independent numba implementation of the same closed loop
give the same force trajectory (over at least 0.2 s, so that the needle is in contact); if they
differ, no speed numbers are reported and the exit code is 1. Then times one simulation, batched
throughput, the gradient and compilation, each in a fresh process, and compares them with the
targets in docs/performance.md. A full run (several minutes) writes
experiments/bench/results/bench.{json,md}, the shipped results; --quick (a few minutes, mostly
compilation; targets not judged) writes runs/bench-quick/. An existing result file of another
configuration is refused unless --force.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from jaxforce.batch import CPU_GROUP
from jaxforce.validation import ParameterError

DEFAULT_SIZES = (1, 16, 256, 4096, 16384)
SHIPPED_OUT = "experiments/bench/results"  # the tracked results docs/performance.md quotes
QUICK_OUT = "runs/bench-quick"  # scratch folder of --quick
MIN_DURATION = 1e-3  # s: one control step of the default world
MAX_DURATION = 1e3  # s: the longest single run or batch run the benchmark times


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=None,
                        help=f"output folder (JSON + Markdown; default {SHIPPED_OUT}, with --quick {QUICK_OUT})")
    parser.add_argument("--quick", action="store_true",
                        help="a short smoke run: sizes 1 and 4, 2 repeats, 0.05 s single runs, 0.02 s batched "
                             "runs, agreement check over 0.2 s")
    parser.add_argument("--repeats", type=int, default=None,
                        help="timed calls per measurement, >= 1 (default 15; quick 2)")
    parser.add_argument("--duration", type=float, default=None,
                        help="single-run and gradient duration, s, in [0.001, 1000] (default 5; quick 0.05)")
    parser.add_argument(
        "--batch-duration", type=float, default=None,
        help="duration of each run in the batched measurements, s, in [0.001, 1000] (default 0.2; quick 0.02; "
             "throughput is per run-step)",
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=None,
                        help=f"batch sizes, each >= 1 (default {' '.join(map(str, DEFAULT_SIZES))}; quick 1 4)")
    parser.add_argument("--devices", type=int, default=2, help="host devices for the sharded batch, >= 1 (default 2)")
    parser.add_argument(
        "--skip", nargs="*", default=(), choices=("batch", "chunked", "sharded", "grad", "float32", "flops", "default_flags",
                                           "vector_width"),
        help="groups to leave out",
    )
    parser.add_argument("--chunk", type=int, default=CPU_GROUP,
                        help=f"runs per group in the grouped batched variant, >= 1 (default {CPU_GROUP}: the batch "
                             "runner's group size, jaxforce.batch.CPU_GROUP)")
    parser.add_argument("--name", default="bench", help="basename of the output files (default bench)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing <out>/<name>.json of another configuration")


def check_flags(args: argparse.Namespace) -> None:
    """Every numeric flag in range (:class:`jaxforce.ParameterError`, before anything runs)."""
    for flag, v in (("--repeats", args.repeats), ("--devices", args.devices), ("--chunk", args.chunk)):
        if v is not None and v < 1:
            raise ParameterError(f"{flag} = {v} is outside the allowed range: an integer >= 1")
    for flag, v in (("--duration", args.duration), ("--batch-duration", args.batch_duration)):
        if v is not None and not (math.isfinite(v) and MIN_DURATION <= v <= MAX_DURATION):
            raise ParameterError(f"{flag} = {v:g} is outside the allowed range: a duration in [{MIN_DURATION:g}, "
                                 f"{MAX_DURATION:g}] s (one control step to the longest benchmarked run)")
    bad = [n for n in args.sizes or () if n < 1]
    if bad:
        raise ParameterError(f"--sizes = {bad[0]} is outside the allowed range: batch sizes >= 1")
    if not args.name.strip() or Path(args.name).name != args.name:
        raise ParameterError(f"--name = {args.name!r} is not allowed: a file basename without '/'")


def config(args: argparse.Namespace) -> dict:
    """The benchmark's configuration from the flags (quick or full defaults where a flag is not given)."""
    quick = args.quick

    def pick(value, quick_default, full_default):
        if value is not None:
            return value
        return quick_default if quick else full_default

    return {
        "repeats": pick(args.repeats, 2, 15),
        "duration": pick(args.duration, 0.05, 5.0),
        "batch_duration": pick(args.batch_duration, 0.02, 0.2),
        "sizes": list(pick(args.sizes, (1, 4), DEFAULT_SIZES)),
        "devices": args.devices,
        "chunk": args.chunk,
        "skip": list(args.skip),
        "quick": quick,
        "max_seconds": 2.0 if quick else 20.0,
    }


def run(args: argparse.Namespace) -> int:
    from jaxforce.rundir import check_same_study

    from .report import run_benchmark

    check_flags(args)
    cfg = config(args)
    out = args.out if args.out is not None else (QUICK_OUT if args.quick else SHIPPED_OUT)
    old = Path(out) / f"{args.name}.json"
    if old.exists() and not args.force:
        check_same_study(old, lambda doc: doc["config"], cfg, "benchmark result")
    return run_benchmark(cfg, out, args.name)
