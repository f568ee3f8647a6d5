"""``jaxforce simulate``: one closed-loop run on the embedded default (or as configured)."""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", default="proposed", help="proposed, wo_smc, pid_dob, mfitsmc (default: proposed)")
    p.add_argument("--params", dest="params_file", default=None, help="parameter file (JSON/TOML) from `jaxforce tune`")
    p.add_argument("--world", default="default", help="world preset: default, ideal, harsh")
    p.add_argument("--membrane", default="single_layer", help="single_layer, two_layer, or a JSON/TOML file with lam, gamma, nu")
    p.add_argument("--reference", default="sinusoid", help="sinusoid, step, ramp, chirp")
    p.add_argument("--freq", type=float, default=0.5, help="reference frequency, Hz (default 0.5)")
    p.add_argument("--peak", type=float, default=0.2, help="reference peak, N (default 0.2)")
    p.add_argument("--preload", type=float, default=0.0, help="reference offset F_pre, N (default 0)")
    p.add_argument("--duration", type=float, default=None, help="s (default: 10 s at 0.2 Hz, else 5 s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--seeds", type=int, default=1, help="number of noise seeds (mean and spread)")
    p.add_argument("--no-noise", dest="noise", action="store_false", help="turn force-sensor noise off")
    p.add_argument("--x0", type=float, default=0.0, help="initial position, m (< 0: start out of contact)")
    p.add_argument("--substeps", type=int, default=None, help="RK4 substeps per sample")
    p.add_argument("--delay", type=int, default=None, help="computational delay, samples")
    p.add_argument("--allow-unstable", action="store_true", help="simulate gains that fail the Hurwitz test")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p.add_argument("--out", default="runs/simulate", help="output folder (default runs/simulate)")
    p.add_argument("--no-plot", dest="plot", action="store_false")


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    from ..io import ensure_writable_dir
    from ..runs import SimulateConfig, metrics_table, run_simulation, save_run

    fields = SimulateConfig.__dataclass_fields__
    cfg = SimulateConfig(**{k: v for k, v in vars(args).items() if k in fields})
    ensure_writable_dir(args.out)  # fail before compiling
    out = run_simulation(cfg)
    print(metrics_table(out))
    print()
    print(out.stability.table())
    files = save_run(out, args.out, plot=args.plot)
    if out.diverged:
        idx, step, why = out.diverged[0]
        print(f"\nWARNING: the run diverged ({why}) at step {step} (t = {step * out.world.Ts:.3f} s)")
    print("\nwrote " + ", ".join(str(f) for f in files))
    return 1 if out.diverged else 0
