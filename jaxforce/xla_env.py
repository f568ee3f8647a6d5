"""XLA flags for jaxforce's entry points (CLI, tests, benchmark workers), set before JAX's backend starts.

``FAST_CPU_FLAGS`` raises XLA:CPU's "small while loop" threshold. XLA:CPU's
thunk runtime dispatches every fused kernel separately (~50-200 ns each); a
scalar closed loop runs ~100 kernels per control step, so dispatch, not
arithmetic, dominates. XLA already compiles a while loop whose body touches
fewer than ``xla_cpu_small_while_loop_byte_threshold`` bytes per iteration
(default 1024) into one kernel (``SmallWhileLoopHoistingPass``); raising the
threshold to 256 KiB makes a whole single-run simulation (and small vmapped
batches) one kernel, while large batches keep the thunk runtime's parallel
kernels. It is a process-wide flag: it is read once, when the CPU backend is
created, so it must be in ``XLA_FLAGS`` before the first JAX computation. It
is set here, from entry points only, never on library import.
"""

from __future__ import annotations

import os

SMALL_LOOP_BYTES = 262144
_SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
FAST_CPU_FLAGS = f"--xla_backend_extra_options={_SMALL_LOOP_OPTION}={SMALL_LOOP_BYTES}"


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask; ``os.cpu_count()`` where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - platforms without affinity masks
        return os.cpu_count() or 1


def _opted_out() -> bool:
    """``JAXFORCE_FAST_CPU_LOOPS=0``: the user does not want the fast-loop flag (nor to hear about it)."""
    return os.environ.get("JAXFORCE_FAST_CPU_LOOPS", "1") == "0"


def xla_flags(fast: bool = True, n_devices: int = 1, base: str | None = None) -> str:
    """The ``XLA_FLAGS`` value for a jaxforce process.

    Args:
      fast: add :data:`FAST_CPU_FLAGS`.
      n_devices: number of host (CPU) devices to expose (``> 1`` for sharding).
      base: flags to keep (default: the current ``XLA_FLAGS``, minus the ones set here).
    """
    base = os.environ.get("XLA_FLAGS", "") if base is None else base
    keep = [f for f in base.split() if not f.startswith(("--xla_backend_extra_options", "--xla_force_host_platform"))]
    if fast:
        keep.append(FAST_CPU_FLAGS)
    if n_devices > 1:
        keep.append(f"--xla_force_host_platform_device_count={n_devices}")
    return " ".join(keep)


class SlowCPULoopWarning(UserWarning):
    """The CPU backend runs without :data:`FAST_CPU_FLAGS`: scalar closed loops are ~5x slower."""


_warned = False


def warn_if_slow_cpu_loops() -> None:
    """Warn once per process if JAX runs on the CPU without the fast-loop flag.

    Called by :func:`jaxforce.simulate`, so that a user script that forgot
    :func:`apply` learns why a single run takes ~50 ms instead of ~10 ms.
    ``JAXFORCE_FAST_CPU_LOOPS=0`` (a deliberate opt-out) silences it.
    """
    global _warned
    if _warned:
        return
    _warned = True
    if _opted_out() or _SMALL_LOOP_OPTION in os.environ.get("XLA_FLAGS", ""):
        return
    import jax

    if jax.default_backend() != "cpu":
        return
    import warnings

    warnings.warn(
        "jaxforce: JAX's CPU backend started without the fast-loop XLA flag, so a closed-loop "
        "simulation runs ~5x slower. Call jaxforce.xla_env.apply() before the first JAX computation, "
        f"or export XLA_FLAGS={FAST_CPU_FLAGS} (JAXFORCE_FAST_CPU_LOOPS=0 silences this warning).",
        SlowCPULoopWarning, stacklevel=3)


def backend_started() -> bool:
    """Whether JAX's backends already exist in this process (then flags come too late)."""
    import sys

    xb = sys.modules.get("jax._src.xla_bridge")
    return bool(xb is not None and getattr(xb, "_backends", None))


def apply(fast: bool = True, n_devices: int = 1) -> bool:
    """Set ``XLA_FLAGS`` for this process if the backend has not started; returns whether it took effect.

    ``JAXFORCE_FAST_CPU_LOOPS=0`` in the environment turns the fast-loop flag off.
    Host devices already requested in ``XLA_FLAGS`` are kept unless ``n_devices > 1``.
    """
    if backend_started():
        return False
    fast = fast and not _opted_out()
    base = os.environ.get("XLA_FLAGS", "")
    if n_devices <= 1:
        held = [f for f in base.split() if f.startswith("--xla_force_host_platform_device_count=")]
        if held:
            n_devices = int(held[-1].split("=")[1])
    os.environ["XLA_FLAGS"] = xla_flags(fast, n_devices, base)
    return True
