"""How the proposed controller's shipped defaults were chosen: a vmapped hand-tuning grid.

Run:  python -m experiments.default_gains [--out DIR]

Stage 1 scans the u_F gains (mu, alpha, beta) with the learning and adaptive
parts off, on the default world (one-sample delay, noise, quantisation) at
0.2, 0.5 and 1 Hz, and prints the best combinations and the stability edge.
Stage 2 scans the RBFNN learning rate kappa (w/o SMC) and stage 3 the SMC
adaptation rate rho and bound Theta with the chosen u_F gains, each averaged
over 3 noise seeds. It writes ``default_gains.json`` and ``default_gains.md``.
"""

from __future__ import annotations

import itertools
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

FREQS = (0.2, 0.5, 1.0)


def _eval(jf, ctrl, make, values, seeds=3, duration=5.0):
    """Mean RMSE, MaxAE, nn share and divergence count per value and frequency (vmapped)."""
    w = jf.world()
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(seeds))
    vals = jnp.asarray(values)
    out = {}
    for f in FREQS:
        ref = jf.sinusoid(f)

        def one(v, k):
            r = jf.simulate(ctrl, make(v), w, ref, k, duration=duration,
                            options=jf.SimOptions(record=False), allow_unstable=True)
            m = jf.metrics(r)
            return m.rmse, m.maxae, m.nn_share, r.status.code

        from jaxforce.batch import vmap_runs

        # one flat run axis of values x seeds through the one batch runner
        vv, kk = jnp.repeat(vals, seeds, axis=0), jnp.tile(keys, (len(vals), 1))
        res = jax.jit(vmap_runs(one))(vv, kk)
        res = [np.asarray(a).reshape(len(vals), seeds) for a in res]
        out[f] = {
            "rmse": np.asarray(res[0]).mean(axis=-1),
            "maxae": np.asarray(res[1]).mean(axis=-1),
            "nn_share": np.asarray(res[2]).mean(axis=-1),
            "diverged": (np.asarray(res[3]) != 0).sum(axis=-1),
        }
    return out


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded  # bad input: one line, exit code 2

    return guarded("python -m experiments.default_gains", lambda: _main(argv))


def _main(argv=None) -> int:
    from jaxforce.validation import Parser  # usage errors in one line, exit code 2
    ap = Parser(prog="python -m experiments.default_gains", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="experiments/default_gains_results")
    args = ap.parse_args(argv)
    from jaxforce.io import ensure_writable_dir

    out = ensure_writable_dir(args.out)  # before the grid is computed
    from jaxforce._xla.flags import apply

    apply(fast=True)  # the same XLA:CPU setting as the jaxforce CLI
    jax.config.update("jax_enable_x64", True)
    import jaxforce as jf

    t0 = time.time()
    base = jf.controller("proposed").default_params()
    rows, md = {}, ["# Hand-tuning grid for the shipped defaults", "",
                    "Command: `python -m experiments.default_gains`. Default world, single-layer membrane, "
                    "5 s per run, mean over 3 noise seeds; RMSE and MaxAE in mN.", ""]

    # Stage 1: u_F gains only.
    grid = list(itertools.product([2.0, 5.0, 10.0, 15.0, 25.0, 40.0, 60.0], [0.003, 0.01, 0.03], [100.0, 300.0, 1000.0, 3000.0]))
    ff = jf.compose(jf.Feedback(), name="feedback")
    idx = np.arange(len(grid))
    G = jnp.asarray(grid)
    res = _eval(jf, ff, lambda i: base.replace(gains=jf.FeedbackGains(G[i, 0], G[i, 1], G[i, 2])), idx)
    score = sum(res[f]["rmse"] for f in FREQS) + 1e3 * sum(res[f]["diverged"] for f in FREQS)
    order = np.argsort(score)
    md += ["## Stage 1: u_F gains (RBFNN and SMC off)", "",
           "| mu | alpha | beta | " + " | ".join(f"RMSE {f:g} Hz | MaxAE {f:g} Hz" for f in FREQS) + " |",
           "|---|---|---|" + "---|---|" * len(FREQS)]
    for i in list(order[:12]) + [int(np.argmax(score))]:
        mu, al, be = grid[i]
        cells = " | ".join(f"{1e3 * res[f]['rmse'][i]:.2f} | {1e3 * res[f]['maxae'][i]:.2f}" for f in FREQS)
        md.append(f"| {mu:g} | {al:g} | {be:g} | {cells} |")
    mus = sorted({g[0] for g in grid})
    lost = [mu for mu in mus if all(max(res[f]["maxae"][i] for f in FREQS) > 0.05 for i in idx if grid[i][0] == mu)]
    md += ["", f"Stability edge (one-sample delay): for mu in {lost} every alpha/beta of the grid loses tracking "
               "(MaxAE > 50 mN at some frequency); the shipped mu = 10 keeps a factor of about 4 from it.", ""]
    rows["stage1"] = [{"mu": g[0], "alpha": g[1], "beta": g[2],
                       **{f"rmse_{f:g}": float(res[f]["rmse"][i]) for f in FREQS},
                       **{f"maxae_{f:g}": float(res[f]["maxae"][i]) for f in FREQS}} for i, g in enumerate(grid)]

    # Stage 2: kappa (w/o SMC) and Stage 3: rho x Theta (proposed), with the shipped u_F gains.
    kappas = [0.0, 3e3, 1e4, 2e4, 5e4, 1e5, 3e5]
    wo = jf.controller("wo_smc")
    r2 = _eval(jf, wo, lambda k: base.replace(rbf=base.rbf.replace(kappa=k)), kappas)
    md += ["## Stage 2: RBFNN learning rate kappa (w/o SMC, shipped u_F gains)", "",
           "| kappa | " + " | ".join(f"RMSE {f:g} Hz | MaxAE {f:g} Hz" for f in FREQS) + " |",
           "|---|" + "---|---|" * len(FREQS)]
    for i, k in enumerate(kappas):
        md.append(f"| {k:g} | " + " | ".join(f"{1e3 * r2[f]['rmse'][i]:.2f} | {1e3 * r2[f]['maxae'][i]:.2f}" for f in FREQS) + " |")
    rows["stage2"] = [{"kappa": k, **{f"rmse_{f:g}": float(r2[f]["rmse"][i]) for f in FREQS}} for i, k in enumerate(kappas)]

    pairs = list(itertools.product([0.0, 5e2, 2e3, 1e4, 1e5], [0.05, 0.1, 0.3]))
    Pp = jnp.asarray(pairs)
    prop = jf.controller("proposed")
    r3 = _eval(jf, prop, lambda i: base.replace(smc=base.smc.replace(rho=Pp[i, 0], theta=Pp[i, 1])), np.arange(len(pairs)))
    md += ["", "## Stage 3: SMC adaptation rate rho and bound Theta (proposed, shipped u_F and kappa)", "",
           "| rho | Theta (V) | " + " | ".join(f"RMSE {f:g} Hz | MaxAE {f:g} Hz | NN share {f:g} Hz" for f in FREQS) + " |",
           "|---|---|" + "---|---|---|" * len(FREQS)]
    for i, (rho, th) in enumerate(pairs):
        cells = " | ".join(f"{1e3 * r3[f]['rmse'][i]:.2f} | {1e3 * r3[f]['maxae'][i]:.2f} | {100 * r3[f]['nn_share'][i]:.0f} %" for f in FREQS)
        md.append(f"| {rho:g} | {th:g} | {cells} |")
    rows["stage3"] = [{"rho": p[0], "theta": p[1], **{f"rmse_{f:g}": float(r3[f]["rmse"][i]) for f in FREQS}}
                      for i, p in enumerate(pairs)]
    md += ["", f"Wall time: {time.time() - t0:.0f} s on {jax.device_count()} device(s), {jax.devices()[0].platform}.", ""]

    from jaxforce.io import atomic_write_text

    atomic_write_text(out / "default_gains.json", json.dumps(rows, indent=1))
    atomic_write_text(out / "default_gains.md", "\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
