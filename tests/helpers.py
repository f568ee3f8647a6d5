"""Shared tolerances and tree comparisons for the tests."""

from __future__ import annotations

import jax
import numpy as np

RTOL = 1e-10
ATOL = 1e-12


def tree_allclose(a, b, rtol: float = RTOL, atol: float = ATOL) -> bool:
    """True when two pytrees have the same structure and all leaves are close."""
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    if ta != tb:
        return False
    return all(np.allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol, equal_nan=True) for x, y in zip(la, lb))


def assert_tree_allclose(a, b, rtol: float = RTOL, atol: float = ATOL) -> None:
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb, f"tree structures differ:\n{ta}\n{tb}"
    for i, (x, y) in enumerate(zip(la, lb)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol, err_msg=f"leaf {i}")


def run_metrics(name: str, params, freq: float = 1.0, duration: float = 2.0, allow_unstable: bool = False):
    """``(metrics, status)`` of one sums-only run of controller ``name`` on the default world."""
    import jaxforce as jf

    ctrl = jf.controller(name)
    res = jf.simulate(ctrl, params, jf.world("default"), jf.sinusoid(freq), jax.random.PRNGKey(0), duration=duration,
                      options=jf.SimOptions(record=False), allow_unstable=allow_unstable)
    return jf.metrics(res), res.status


def assert_module_refuses(module: str, args: list, words: list, out=None, timeout: float = 300) -> None:
    """``python -m module *args`` exits 2 with one stderr line holding every one of ``words``, and has not
    created ``out`` (a folder it was pointed at): the bad-input rule, checked from outside the process."""
    import subprocess
    import sys
    from pathlib import Path

    run = subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                         timeout=timeout)
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip().count("\n") == 0 and all(w in run.stderr for w in words), run.stderr
    assert out is None or not Path(out).exists()
