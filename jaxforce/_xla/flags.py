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

On a CPU with AVX-512 the fast flags also ask XLA:CPU for 512-bit vectors
(``--xla_cpu_prefer_vector_width=512``; XLA's default is 256). A batch's
elementwise kernels (RK4 stages, the Hunt-Crossley power, friction, RBF
features) then run 8 float64 lanes per instruction instead of 4: 1.3-1.4x
float64 sweep throughput with a swept Hunt-Crossley exponent, 1.0-1.1x with it
fixed, in interleaved runs; bitwise-identical results
(``python -m jaxforce.sweep.bench`` measures it in the same run). A
``--xla_cpu_prefer_vector_width`` the user already put in ``XLA_FLAGS`` is
kept.
"""

from __future__ import annotations

import os

SMALL_LOOP_BYTES = 262144
_SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
FAST_CPU_FLAGS = f"--xla_backend_extra_options={_SMALL_LOOP_OPTION}={SMALL_LOOP_BYTES}"
_VECTOR_WIDTH = "--xla_cpu_prefer_vector_width"
WIDE_VECTOR_BITS = 512


def cpu_has_avx512(cpuinfo: str = "/proc/cpuinfo") -> bool:
    """Whether this machine's CPU has AVX-512 (``avx512f`` among its flags; False where unknown)."""
    try:
        with open(cpuinfo) as f:
            for line in f:
                if line.startswith("flags"):
                    return "avx512f" in line.split(":", 1)[1].split()
    except OSError:
        pass
    return False


def preferred_vector_width(flags: str | None = None) -> str | None:
    """The ``--xla_cpu_prefer_vector_width`` value set in ``flags`` (default: ``XLA_FLAGS``), or None."""
    flags = os.environ.get("XLA_FLAGS", "") if flags is None else flags
    vals = [f.split("=", 1)[1] for f in flags.split() if f.startswith(_VECTOR_WIDTH + "=")]
    return vals[-1] if vals else None


def _vector_width_flag(vector_width: int | None) -> str | None:
    """The vector-width flag to add: ``None`` = auto (512 on AVX-512 CPUs), 0 = XLA's default."""
    if vector_width is None:
        vector_width = WIDE_VECTOR_BITS if cpu_has_avx512() else 0
    if vector_width not in (0, 128, 256, 512):
        raise ValueError(f"vector_width must be one of None, 0, 128, 256, 512; got {vector_width!r}")
    return f"{_VECTOR_WIDTH}={vector_width}" if vector_width else None


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask; ``os.cpu_count()`` where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - platforms without affinity masks
        return os.cpu_count() or 1


def _opted_out() -> bool:
    """``JAXFORCE_FAST_CPU_LOOPS=0``: the user does not want the fast-loop flag (nor to hear about it)."""
    return os.environ.get("JAXFORCE_FAST_CPU_LOOPS", "1") == "0"


def xla_flags(fast: bool = True, n_devices: int = 1, base: str | None = None, vector_width: int | None = None) -> str:
    """The ``XLA_FLAGS`` value for a jaxforce process.

    Args:
      fast: add :data:`FAST_CPU_FLAGS` (and, see ``vector_width``, the wide-vector preference).
      n_devices: number of host (CPU) devices to expose (``> 1`` for sharding).
      base: flags to keep (default: the current ``XLA_FLAGS``, minus the ones set here).
      vector_width: with ``fast``, XLA:CPU's preferred vector width in bits. ``None`` (auto):
        512 on a CPU with AVX-512, unless ``base`` already sets a width (then that one is kept);
        0: XLA's default (no flag); 128, 256, 512: that width, replacing one in ``base``.
    """
    base = os.environ.get("XLA_FLAGS", "") if base is None else base
    strip = ("--xla_backend_extra_options", "--xla_force_host_platform")
    if fast and vector_width is not None:
        strip += (_VECTOR_WIDTH,)
    keep = [f for f in base.split() if not f.startswith(strip)]
    if fast:
        keep.append(FAST_CPU_FLAGS)
        width = None if preferred_vector_width(" ".join(keep)) else _vector_width_flag(vector_width)
        if width:
            keep.append(width)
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
        "simulation runs ~5x slower. Call jaxforce._xla.flags.apply() before the first JAX computation, "
        f"or export XLA_FLAGS={FAST_CPU_FLAGS} (JAXFORCE_FAST_CPU_LOOPS=0 silences this warning).",
        SlowCPULoopWarning, stacklevel=3)


def backend_started() -> bool:
    """Whether JAX's backends already exist in this process (then flags come too late)."""
    import sys

    xb = sys.modules.get("jax._src.xla_bridge")
    return bool(xb is not None and getattr(xb, "_backends", None))


def apply(fast: bool = True, n_devices: int = 1, vector_width: int | None = None) -> bool:
    """Set ``XLA_FLAGS`` for this process if the backend has not started; returns whether it took effect.

    ``JAXFORCE_FAST_CPU_LOOPS=0`` in the environment turns the fast flags off.
    Host devices already requested in ``XLA_FLAGS`` are kept unless ``n_devices > 1``;
    ``vector_width`` as in :func:`xla_flags`.
    """
    if backend_started():
        return False
    fast = fast and not _opted_out()
    base = os.environ.get("XLA_FLAGS", "")
    if n_devices <= 1:
        held = [f for f in base.split() if f.startswith("--xla_force_host_platform_device_count=")]
        if held:
            n_devices = int(held[-1].split("=")[1])
    os.environ["XLA_FLAGS"] = xla_flags(fast, n_devices, base, vector_width)
    return True
