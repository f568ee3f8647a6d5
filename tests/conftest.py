"""Test configuration: float64 everywhere (never set on library import), and one compilation cache
per test session."""

import atexit
import os
import shutil
import tempfile

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "standard")

# Many tests build the same closed loop afresh (a new Tuner, objective or CLI call each time), which
# jit compiles again. JAX's persistent compilation cache, in a folder of this test session only (fresh
# on every run, removed at exit), serves the repeats: same executables, so the same values bit for
# bit. The process that starts first (pytest itself, before pytest-xdist starts its workers) makes the
# folder and removes it; the workers inherit its path, so a program compiled on one is read by both.
_CACHE_ENV = "JAXFORCE_TESTS_XLA_CACHE"
_CACHE = os.environ.get(_CACHE_ENV, "")
if not os.path.isdir(_CACHE):
    _CACHE = tempfile.mkdtemp(prefix="jaxforce-tests-xla-")
    os.environ[_CACHE_ENV] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

# The entry points' XLA:CPU setting (one kernel per scalar closed loop), before any JAX computation.
from jaxforce._xla.flags import apply  # noqa: E402

apply(fast=True)
