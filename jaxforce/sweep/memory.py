"""Memory of a sweep: per-point estimate, the limit, and the chunk size that fits.

Two budgets are checked before anything compiles:

* a *chunk* on the devices: :func:`bytes_per_point` per point (no trajectory
  is stored; what scales with the horizon is the ``(n_steps,)`` force-noise
  draw and the scan's copy of it), against :func:`available_memory` or the
  user's limit; too large a chunk is shrunk (saying so) or refused;
* the *table* on the host: :func:`table_bytes` for the whole design, which no
  chunking reduces; too large a design is refused.
"""

from __future__ import annotations

import os
from typing import NamedTuple

from ..validation import ParameterError

#: Host bytes per (controller, point) row of the point table and its chunk results (~30 columns).
ROW_BYTES = 512


def bytes_per_point(n_steps: int, itemsize: int, reference_swept: bool = False) -> int:
    """Estimated device memory of one point of a chunk, bytes.

    XLA's memory analysis of a compiled chunk gives about two words per step
    (78.5 MiB for 1024 float64 runs of 5000 steps); the estimate is three words
    per step (50 % margin) plus 16 KiB for the carry, controller state and
    outputs. A swept reference adds its per-point ``(F_d, dF_d)`` tables, which
    the simulation evaluates before its loop: two more words per step in the
    same analysis, estimated as three.
    """
    words = 3 + (3 if reference_swept else 0)
    return int(words * itemsize * n_steps + 16 * 1024)


def table_bytes(n_points: int, n_controllers: int) -> int:
    """Estimated host memory of the point table of a design, bytes."""
    return int(n_points) * int(n_controllers) * ROW_BYTES


def host_memory() -> int:
    """Bytes of host memory available now (``MemAvailable``)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:  # pragma: no cover - non-Linux
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES"))


def available_memory() -> int:
    """Bytes a chunk may use on one device: half the host's available memory on CPU,
    80 % of the accelerator's free memory otherwise."""
    import jax

    dev = jax.local_devices()[0]
    if dev.platform != "cpu":
        try:
            stats = dev.memory_stats() or {}
            if "bytes_limit" in stats:
                return int(0.8 * (stats["bytes_limit"] - stats.get("bytes_in_use", 0)))
        except Exception:  # pragma: no cover - backends without memory_stats
            pass
    return host_memory() // 2


class ChunkFit(NamedTuple):
    """The chunk size that fits and, when it had to be shrunk, the note that says so."""

    chunk: int
    note: str | None


def _mib(b: float) -> str:
    """A byte count for a message (B, KiB, MiB or GiB)."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if b >= size:
            return f"{b / size:.1f} {unit}"
    return f"{b:.0f} B"


def fit_chunk(chunk: int, bpp: int, limit: float, n_devices: int, on_cpu: bool, n_steps: int,
              refuse: bool) -> ChunkFit:
    """Shrink ``chunk`` to fit ``limit`` bytes per device, or refuse.

    Host devices share one memory (the whole chunk counts); accelerators each
    hold ``chunk / n_devices`` points. ``chunk`` and the returned chunk are
    multiples of ``n_devices`` (a chunk is split evenly over the devices), so
    the chunk that runs is the one that was checked.

    Raises:
      ParameterError: not even one point fits (say what to change), or the
        chunk does not fit and ``refuse`` is set (say which chunk size would).
    """
    share = lambda c: c if on_cpu else -(-c // n_devices)
    need = share(chunk) * bpp
    if need <= limit:
        return ChunkFit(chunk, None)
    fit = int(limit // bpp) // n_devices * n_devices if on_cpu else int(limit // bpp) * n_devices
    what = (f"a chunk of {chunk} points needs about {_mib(need)} ({bpp / 2**10:.0f} KiB per point for "
            f"{n_steps} steps) but the memory limit is {_mib(limit)}")
    if fit < 1:
        least = bpp * (n_devices if on_cpu else 1)
        alone = "one point alone" if least == bpp else f"one point on each of the {n_devices} host devices"
        raise ParameterError(f"sweep: {what}; {alone} does not fit: shorten --duration, or raise "
                             f"--memory-limit to at least {least} bytes")
    if refuse:
        raise ParameterError(f"sweep: {what}; set --chunk-size to at most {fit}, or drop --refuse-large "
                             "to shrink the chunk automatically")
    return ChunkFit(fit, f"{what}: chunk size shrunk to {fit}")


def check_table(n_points: int, n_controllers: int, limit: int | None = None) -> None:
    """Refuse a design whose point table would not fit half the host's memory."""
    need = table_bytes(n_points, n_controllers)
    limit = host_memory() // 2 if limit is None else limit
    if need > limit:
        raise ParameterError(
            f"sweep: {n_points} points x {n_controllers} controller(s) need about {_mib(need)} of host memory "
            f"for the point table, more than {_mib(limit)}; split the design into several sweeps"
        )
