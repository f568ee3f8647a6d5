"""How much of the tissue box a gain set's certificate covers: the share of sampled box membranes on
which the linearised sampled loop (:func:`jaxforce.loop_radii`, at the certificate's forces) is
unstable.

A tuned set is certified on its training and held-out membranes only; this measures the rest of the
box. Usage::

    python -m tuning.tissue.stable_share --n 1024 --seed 77 --out DIR \\
        proposed=tuning/results/tissue_box/proposed/best_params.json [controller=FILE|default ...]

Writes ``DIR/stable_share.json`` (with the manifest of the run) and prints, per set, the share and its
split by bands of each tissue column (``by_tissue``: ``lam``, ``a_hc``, ``nu``;
:data:`tuning.tissue.box.BAND_EDGES`), which says where in the box the loop is unstable.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxforce as jf
from jaxforce._pytree import strong_floats
from jaxforce.controllers import controller
from jaxforce.io import read_params_file
from jaxforce.validation import ParameterError
from jaxforce.world import a_hc_from_gamma
from tuning.objective import sample_membranes
from tuning.tissue.box import BAND_EDGES, band_rates

FORCES = (0.02, 0.1, 0.2)


def radii_on(controller: str, params_file: str, lam, gamma, nu, forces=FORCES) -> np.ndarray:
    """Worst radius over ``forces`` on each membrane ``(lam N/m^nu, gamma N s/m^(nu+1), nu)`` (arrays ``(n,)``),
    default world; ``params_file`` ``"default"``: the shipped defaults."""
    ctrl = jf.controller(controller)
    params = ctrl.default_params() if params_file == "default" else jf.load_params(params_file, controller)[1]
    lam, gamma, nu = (jnp.asarray(a, dtype=jnp.result_type(float)) for a in (lam, gamma, nu))
    w0 = jf.world("default")
    worlds = jax.vmap(lambda l, g, v: w0.replace(membrane=w0.membrane.replace(lam=l, gamma=g, nu=v)))(lam, gamma, nu)
    return np.asarray(_worst_radii(ctrl, strong_floats(params), worlds, jnp.asarray(forces, dtype=lam.dtype)))


@partial(jax.jit, static_argnums=0)
def _worst_radii(ctrl, params, worlds, F):
    """Worst radius over the forces ``F`` (N) on each of ``worlds``, ``(n,)``. The parameters are an argument,
    not a constant, so every set of one controller runs the same compiled program."""
    return jnp.max(jf.loop_radii(ctrl, params, worlds, F), axis=1)


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded

    return guarded("python -m tuning.tissue.stable_share", lambda: _main(argv))


def _main(argv) -> int:
    from jaxforce.validation import Parser  # usage errors in one line, exit code 2
    ap = Parser(prog="python -m tuning.tissue.stable_share", description=__doc__.split("\n\n")[0])
    ap.add_argument("sets", nargs="+", help="controller=params.json (or controller=default)")
    ap.add_argument("--n", type=int, default=1024, help="box membranes sampled, 1..65536 (default 1024)")
    ap.add_argument("--seed", type=int, default=77, help="sampler seed, >= 0 (default 77)")
    ap.add_argument("--out", default=None, help="folder for stable_share.json (default: print only)")
    a = ap.parse_args(argv)
    if not 1 <= a.n <= 65536:
        raise ParameterError(f"--n = {a.n} is outside the allowed range 1..65536")
    if a.seed < 0:
        raise ParameterError(f"--seed = {a.seed} is outside the allowed range >= 0")
    pairs = []
    for s in a.sets:
        ctrl, sep, path = s.partition("=")
        if not sep or not ctrl or not path:
            raise ParameterError(f"set {s!r} is not controller=params.json (or controller=default)")
        if path != "default" and not Path(path).is_file():
            raise ParameterError(f"set {s!r}: params file {path!r} does not exist")
        controller(ctrl)  # an unknown name: the list of controllers, before anything compiles
        if path != "default":
            read_params_file(path, expect=ctrl)  # a file of another controller, or a bad one: before any set runs
        pairs.append((ctrl, path))
    jax.config.update("jax_enable_x64", True)
    lam, gamma, nu = sample_membranes(a.n, a.seed)
    columns = {"lam": lam, "a_hc": a_hc_from_gamma(gamma, lam), "nu": nu}
    rows = []
    for ctrl, path in pairs:
        r = radii_on(ctrl, path, lam, gamma, nu)
        bad = r > 1.0
        row = {"controller": ctrl, "params": path, "unstable_share": float(np.mean(bad)),
               "median_radius": float(np.median(r)), "worst_radius": float(np.max(r)),
               "by_tissue": {k: band_rates(x, bad, BAND_EDGES[k], k, "unstable_share") for k, x in columns.items()}}
        rows.append(row)
        print(f"{ctrl:8s} {path}: linearised loop unstable on {100 * row['unstable_share']:.1f} % of {a.n} box "
              f"membranes (median radius {row['median_radius']:.4f}, worst {row['worst_radius']:.3f})", flush=True)
        for k, bands in row["by_tissue"].items():
            cells = ", ".join(f"[{b[k][0]:g}, {b[k][1]:g}] {100 * b['unstable_share']:.1f} %" for b in bands)
            print(f"{'':8s}   by {k}: {cells}", flush=True)
    if a.out:
        from jaxforce.io import ensure_writable_dir, manifest, write_json

        config = {"n": a.n, "seed": a.seed, "forces": list(FORCES), "sets": a.sets}
        write_json(ensure_writable_dir(a.out) / "stable_share.json",
                   {**config, "rows": rows, "manifest": manifest(config, seed=a.seed)})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
