"""The one batch runner: a function of one run, applied to a batch of runs.

Sweeps, tuning and the experiments all batch their simulations through this module:

* :func:`vmap_runs` is ``jax.vmap`` over the leading (run) axis, pure and
  differentiable; on CPU it runs the batch as ``lax.map`` over vmapped groups
  of :data:`CPU_GROUP` runs, and switches the loop's layout hints on for them
  (:mod:`jaxforce._xla.hints`);
* :func:`shard_runs` is :func:`vmap_runs` with the batch split over
  ``jax.devices()`` (``jax.shard_map`` over a 1-D mesh, jitted); batched
  tuning (:class:`tuning.optimize.BatchedTuner`) steps through it;
* :class:`Sharded` is :func:`shard_runs` compiled once for a fixed batch,
  numpy in and out, multi-host after ``jax.distributed.initialize()``: every
  process feeds its addressable shards and receives the whole result.

Why groups on CPU: a group's whole simulation is small enough for XLA:CPU to
compile its time loop into one kernel (:mod:`jaxforce._xla.flags`), which
removes the ~70 small per-step kernels a plain vmap of hundreds of runs
dispatches (1.05-1.2x in same-process A/Bs, docs/performance.md). On other
platforms (GPU), and on a CPU with fewer devices than cores (where XLA spreads
a large vmapped kernel over the idle cores), the batch is one vmap.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import numpy as np

from ._xla import hints as _hints
from ._xla.layout import MAX_GROUP

CPU_GROUP = 32
"""Runs per vmapped group on CPU (16 and 48 were slower in float64; 64 exceeds XLA's small-loop threshold)."""


def group_size() -> int:
    """:data:`CPU_GROUP` on CPU with at least one device per usable core, else 0 (one plain vmap)."""
    import jax

    from ._xla.flags import usable_cores

    cpu = jax.devices()[0].platform == "cpu"
    return CPU_GROUP if cpu and len(jax.local_devices()) >= usable_cores() else 0


def vmap_runs(fn: Callable, in_axes: int | None | Sequence[int | None] = 0, *, group: int | str = "auto",
              hints: bool | str = "auto") -> Callable:
    """``fn`` of one run, applied to a batch of runs along the leading axis of its batched arguments.

    Same values as ``jax.vmap(fn, in_axes)`` (bit for bit: the hints change
    layouts, not arithmetic); composes with ``jit``, ``grad`` and ``vmap``.

    Args:
      fn: a function of one run's arguments returning a pytree.
      in_axes: per positional argument, 0 (batched on its leading axis) or
        ``None`` (shared by every run); one value for all arguments.
      group: runs per vmapped group (``lax.map(..., batch_size=group)``); 0:
        one vmap; ``"auto"``: :func:`group_size`.
      hints: the loop's layout hints (:mod:`jaxforce._xla.hints`); ``"auto"``:
        on for groups of at most :data:`jaxforce._xla.layout.MAX_GROUP` runs.

    Returns:
      The batched function, with the run axis leading every output leaf.
    """
    import jax

    def batched(*args):
        axes = tuple(in_axes) if isinstance(in_axes, (tuple, list)) else (in_axes,) * len(args)
        if len(axes) != len(args) or any(a not in (0, None) for a in axes):
            raise ValueError(f"vmap_runs: in_axes must give 0 or None per argument; got {in_axes!r}")
        mapped = [i for i, a in enumerate(axes) if a == 0]
        if not mapped:
            raise ValueError("vmap_runs: at least one argument must be batched (in_axes 0)")
        leaves = [l for i in mapped for l in jax.tree_util.tree_leaves(args[i])]
        if not leaves:
            raise ValueError("vmap_runs: the batched arguments have no arrays (all None?)")
        n = leaves[0].shape[0]
        g = group_size() if group == "auto" else int(group)
        use = bool(g) and g <= MAX_GROUP if hints == "auto" else bool(hints)

        def one(*a):
            with _hints.enabled(use):
                return fn(*a)

        if not g or n <= g:
            return jax.vmap(one, in_axes=axes)(*args)

        def per_run(m):
            full = list(args)
            for i, v in zip(mapped, m):
                full[i] = v
            return one(*full)

        return jax.lax.map(per_run, tuple(args[i] for i in mapped), batch_size=g)

    return batched


def batch_mesh(devices: Sequence[Any] | None = None):
    """The 1-D device mesh ``("batch",)`` batches are split over (default ``jax.devices()``)."""
    import jax
    from jax.sharding import Mesh

    return Mesh(np.array(list(devices) if devices is not None else jax.devices()), ("batch",))


def shard_runs(fn: Callable, in_axes: int | None | Sequence[int | None] = 0, *, group: int | str = "auto",
               mesh: Any = None) -> Callable:
    """:func:`vmap_runs` of ``fn``, jitted, with the batch split evenly over the devices of ``mesh``.

    Each device runs ``vmap_runs(fn, in_axes, group=group)`` on its share of
    the batched arguments; the shared ones (``in_axes`` ``None``) are
    replicated. Same values as the unsharded batch (the runs are
    independent). The batch size must be a multiple of the device count
    (:func:`pad_batch` makes it one).

    Args:
      fn, in_axes, group: as in :func:`vmap_runs`.
      mesh: the device mesh (default :func:`batch_mesh`).

    Returns:
      The jitted batched function, outputs sharded along their leading axis.
    """
    import jax
    from jax.sharding import PartitionSpec

    mesh = batch_mesh() if mesh is None else mesh

    def call(*args):
        axes = tuple(in_axes) if isinstance(in_axes, (tuple, list)) else (in_axes,) * len(args)
        specs = tuple(PartitionSpec("batch") if a == 0 else PartitionSpec() for a in axes)
        return jax.shard_map(vmap_runs(fn, in_axes, group=group), mesh=mesh, in_specs=specs,
                             out_specs=PartitionSpec("batch"), check_vma=False)(*args)

    return jax.jit(call)


def pad_batch(tree: Any, multiple: int) -> tuple[Any, int]:
    """``(tree padded along its leading axis to a multiple of multiple, original size)``.

    The padding repeats the last row, so padded runs are valid runs whose
    results are dropped (``out[:n]``).
    """
    import jax
    import jax.numpy as jnp

    n = jax.tree_util.tree_leaves(tree)[0].shape[0]
    extra = -n % int(multiple)
    if not extra:
        return tree, n
    return jax.tree_util.tree_map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], extra, axis=0)]), tree), n


class Sharded:
    """A batch function compiled once for a fixed batch size and split over ``jax.devices()``.

    Args:
      point: function of one run's arrays (each argument one row of the batch)
        returning a dict of per-run arrays.
      example: per argument, a ``(dtype, row shape)`` pair (the batch axis excluded).
      batch: runs per call; a multiple of the device count.
      group: as in :func:`vmap_runs` (each device's share is one :func:`vmap_runs`).

    Attributes:
      compile_s: compile time, s.
      memory: XLA's memory analysis of the compiled call, bytes (empty where unsupported).
    """

    def __init__(self, point: Callable, example: Sequence[tuple[Any, tuple[int, ...]]], batch: int, *,
                 group: int | str = "auto"):
        import jax
        from jax.sharding import NamedSharding, PartitionSpec

        self.mesh = batch_mesh()
        fn = shard_runs(point, group=group, mesh=self.mesh)
        self.batch = int(batch)
        self.dtypes = [np.dtype(d) for d, _ in example]
        self.shardings = [NamedSharding(self.mesh, PartitionSpec("batch", *([None] * len(s)))) for _, s in example]
        t0 = time.perf_counter()
        self.compiled = fn.lower(*(
            jax.ShapeDtypeStruct((self.batch,) + tuple(s), d, sharding=sh)
            for (d, s), sh in zip(example, self.shardings)
        )).compile()
        self.compile_s = time.perf_counter() - t0
        try:
            ma = self.compiled.memory_analysis()
            self.memory = {k: int(getattr(ma, k))
                           for k in ("temp_size_in_bytes", "argument_size_in_bytes", "output_size_in_bytes")}
        except Exception:  # pragma: no cover - backends without memory analysis
            self.memory = {}

    def __call__(self, *arrays: np.ndarray) -> dict[str, np.ndarray]:
        """Run one batch (numpy in, numpy out); every process passes the same full arrays."""
        import jax

        args = []
        for a, d, sh in zip(arrays, self.dtypes, self.shardings):
            a = np.ascontiguousarray(a, dtype=d)
            args.append(jax.make_array_from_callback(a.shape, sh, lambda i, a=a: a[i]))
        out = self.compiled(*args)
        if jax.process_count() > 1:
            from jax.experimental import multihost_utils

            out = multihost_utils.process_allgather(out, tiled=True)
        return {k: np.asarray(v) for k, v in out.items()}
