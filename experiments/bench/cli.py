"""``jaxforce bench``: jaxforce against the numba reference; writes JSON and a Markdown table.

The CLI parses arguments and calls :mod:`.measure` / :mod:`.report`; the
measurements run in worker processes (see :mod:`.measure`).
"""

from __future__ import annotations

import argparse

from jaxforce.batch import CPU_GROUP

from .report import run_benchmark

DEFAULT_SIZES = (1, 16, 256, 4096, 16384)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="experiments/bench/results", help="output folder (JSON + Markdown)")
    parser.add_argument("--quick", action="store_true", help="tiny sizes and few repeats (for tests)")
    parser.add_argument("--repeats", type=int, default=None, help="timed calls per measurement (default 15; quick 2)")
    parser.add_argument("--duration", type=float, default=None, help="single-run and gradient duration, s (default 5)")
    parser.add_argument(
        "--batch-duration", type=float, default=None,
        help="duration of each run in the batched measurements, s (default 0.2; throughput is per run-step)",
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=None, help=f"batch sizes (default {DEFAULT_SIZES})")
    parser.add_argument("--devices", type=int, default=2, help="host devices for the sharded batch (default 2)")
    parser.add_argument(
        "--skip", nargs="*", default=(), choices=("batch", "chunked", "sharded", "grad", "float32", "flops", "default_flags",
                                           "vector_width"),
        help="groups to leave out",
    )
    parser.add_argument("--chunk", type=int, default=CPU_GROUP,
                        help=f"runs per group in the grouped batched variant (default {CPU_GROUP}: the batch "
                             "runner's group size, jaxforce.batch.CPU_GROUP)")
    parser.add_argument("--name", default="bench", help="basename of the output files")


def run(args: argparse.Namespace) -> int:
    quick = args.quick
    cfg = {
        "repeats": args.repeats or (2 if quick else 15),
        "duration": args.duration or (0.05 if quick else 5.0),
        "batch_duration": args.batch_duration or (0.02 if quick else 0.2),
        "sizes": list(args.sizes or ((1, 4) if quick else DEFAULT_SIZES)),
        "devices": args.devices,
        "chunk": args.chunk,
        "skip": list(args.skip),
        "quick": quick,
        "max_seconds": 2.0 if quick else 20.0,
    }
    return run_benchmark(cfg, args.out, args.name)
