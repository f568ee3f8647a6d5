"""Per-element cost of the loop's elementwise functions, in the shape a sweep group runs them.

    python -m experiments.bench.micro                 # 32 lanes, 20000 iterations, float64
    python -m experiments.bench.micro --lanes 512     # one vmapped chunk's share instead

Each function ``f`` runs inside one jitted ``fori_loop`` over a ``(lanes,)``
array, ``x <- 0.999 x + 1e-4 f(3 x)``, so every iteration depends on the one
before (as the RK4 stages of the simulation do) and, with the entry points' XLA
flags, the whole loop is one kernel. Reported: median wall ns per element and
iteration, minus the same loop with ``f`` the identity. All functions are
compiled first and then timed interleaved, call by call. ``poly_exp`` is a
plain Cody-Waite + degree-12 Taylor ``exp`` (clamped to ``[-700, 700]``),
measured only as a yardstick for XLA's own ``exp``; the library does not use
it.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time

_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10


def poly_exp(x):
    """``exp(x)`` by range reduction to ``|r| <= ln2/2`` and a degree-12 Taylor polynomial (float64)."""
    import jax
    import jax.numpy as jnp

    x = jnp.clip(x, -700.0, 700.0)
    k = jnp.round(x * _LOG2E)
    r = (x - k * _LN2_HI) - k * _LN2_LO
    p = jnp.full_like(r, 1.0 / math.factorial(12))
    for n in range(11, -1, -1):
        p = p * r + 1.0 / math.factorial(n)
    scale = jax.lax.bitcast_convert_type((k.astype(jnp.int64) + 1023) << 52, jnp.float64)
    return p * scale


def functions() -> dict:
    import jax.numpy as jnp

    return {
        "identity": lambda x: x,
        "exp(-x^2)": lambda x: jnp.exp(-x * x),
        "tanh": jnp.tanh,
        "exp(-x^2) * tanh(x)": lambda x: jnp.exp(-x * x) * jnp.tanh(x),
        "sqrt(1 + x^2)": lambda x: jnp.sqrt(1.0 + x * x),
        "1 / (1 + x^2)": lambda x: 1.0 / (1.0 + x * x),
        "poly_exp(-x^2)": lambda x: poly_exp(-x * x),
    }


def run(lanes: int, iterations: int, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp

    x0 = jnp.linspace(-1.0, 1.0, lanes)
    compiled = {}
    for name, f in functions().items():
        loop = jax.jit(lambda x, f=f: jax.lax.fori_loop(0, iterations, lambda i, x: 0.999 * x + 1e-4 * f(3.0 * x), x))
        compiled[name] = loop.lower(x0).compile()
        compiled[name](x0).block_until_ready()
    times = {k: [] for k in compiled}
    for _ in range(repeats):
        for k, c in compiled.items():
            t0 = time.perf_counter()
            c(x0).block_until_ready()
            times[k].append(time.perf_counter() - t0)
    per = {k: statistics.median(v) / (lanes * iterations) * 1e9 for k, v in times.items()}
    xs = jnp.linspace(-50.0, 5.0, 100001)
    err = float(jnp.max(jnp.abs(poly_exp(xs) - jnp.exp(xs)) / jnp.exp(xs)))
    rows = [{"function": k, "ns_per_element": per[k], "ns_over_identity": per[k] - per["identity"]} for k in per]
    return {"lanes": lanes, "iterations": iterations, "repeats": repeats, "dtype": str(x0.dtype),
            "poly_exp_max_rel_err": err, "rows": rows}


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded  # bad input: one line, exit code 2

    return guarded("python -m experiments.bench.micro", lambda: _main(argv))


def _main(argv=None) -> int:
    from jaxforce.validation import Parser  # usage errors in one line, exit code 2
    ap = Parser(prog="python -m experiments.bench.micro", description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", type=int, default=32, help="array length (default 32: one sweep group)")
    ap.add_argument("--iterations", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", default=None, help="also write the result here")
    a = ap.parse_args(argv)
    for flag, v in (("--lanes", a.lanes), ("--iterations", a.iterations), ("--repeats", a.repeats)):
        if v < 1:
            from jaxforce import ParameterError

            raise ParameterError(f"{flag} = {v}; allowed: an integer >= 1")
    from jaxforce._xla.flags import apply

    apply()
    import jax

    jax.config.update("jax_enable_x64", True)
    res = run(a.lanes, a.iterations, a.repeats)
    print(f"{res['lanes']} lanes x {res['iterations']} dependent iterations, {res['dtype']}, "
          f"median of {res['repeats']} interleaved calls (XLA_FLAGS from jaxforce.xla_env)")
    print(f"{'function':22s} {'ns/element':>11s} {'over identity':>14s}")
    for r in res["rows"]:
        print(f"{r['function']:22s} {r['ns_per_element']:11.2f} {r['ns_over_identity']:14.2f}")
    print(f"poly_exp max relative error on [-50, 5]: {res['poly_exp_max_rel_err']:.1e}")
    if a.json:
        from jaxforce.io import atomic_write_text

        atomic_write_text(a.json, json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
