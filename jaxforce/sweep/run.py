"""Running a plan: chunk by chunk through :class:`jaxforce.batch.Sharded`, resumable.

Each chunk is one compiled call of the point function (apply the row to the
base world / parameters / reference, :func:`jaxforce.simulate` with running
sums only, :func:`jaxforce.from_accumulators`), split over every device. The
last chunk is padded by repeating its last point, so every chunk has one shape
and compiles once; the compiled runner is cached on everything but the design
values. With an output folder every chunk is written atomically together with
a fingerprint of the sweep; a rerun reuses the chunks whose fingerprint
matches. Given a :class:`jaxforce.rundir.RunDir` (``jaxforce sweep`` prepares
one with :func:`run_record`, so the one overwrite and resume policy of
:mod:`jaxforce.rundir` applies), every chunk is also recorded as a part of the
run folder, and only recorded chunks are reused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from .._pytree import to_dict
from ..analysis.status import StatusThresholds
from ..io import atomic_savez
from ..rundir import RunDir
from ..rundir import fingerprint as config_fingerprint
from .config import METRIC_FIELDS, SweepConfig
from .plan import SweepPlan, plan
from .targets import apply_point


def _blob(p: SweepPlan, name: str, params: Any) -> dict:
    """Everything a chunk's results depend on, except the design values."""
    return {
        "controller": name, "params": to_dict(params), "world": to_dict(p.world), "reference": to_dict(p.reference),
        "n_steps": p.n_steps, "options": dataclasses.asdict(p.options), "x0": p.config.x0,
        "dtype": p.config.dtype, "names": list(p.design.names),
    }


def _hash(blob: dict, *arrays: np.ndarray) -> str:
    h = hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode())
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:32]


def fingerprint(p: SweepPlan, name: str, params: Any) -> str:
    """Hash of everything that determines a controller's chunk results (design values and seeds included)."""
    return _hash(_blob(p, name, params), p.design.values, p.design.seeds)


# SweepConfig fields that change no simulated number: chunking, memory, the pass criterion, the plots.
_NOT_RECORDED = ("chunk_size", "memory_limit", "too_large", "metric", "threshold", "cvar_alpha", "heatmap",
                 "heatmap_metric", "formats", "dpi", "params_files")


def run_record(p: SweepPlan) -> dict:
    """The config of a sweep's run folder (:func:`jaxforce.rundir.prepare`): what its chunks depend on.

    The sweep config less :data:`_NOT_RECORDED` (so a new threshold or plot format reuses the chunks),
    each controller's parameter values (not the file they came from), the resolved world (a
    ``--membrane`` file's values, so that a refusal names the value that changed), and each controller's
    chunk fingerprint (:func:`fingerprint`: the resolved world, reference, design values and seeds).
    """
    cfg = {k: v for k, v in p.config.as_dict().items() if k not in _NOT_RECORDED}
    if p.config.status == StatusThresholds():  # (the default: left out, so folders from before [status] resume;
        del cfg["status"]                       # the chunk fingerprints hold the thresholds either way)
    return {"config": cfg, "params": {n: to_dict(prm) for n, _, prm in p.controllers}, "world": to_dict(p.world),
            "resolved_fingerprint": {n: fingerprint(p, n, prm) for n, _, prm in p.controllers}}


def part_name(name: str, start: int, stop: int) -> str:
    """The run-folder part of controller ``name``'s chunk of points ``[start, stop)``."""
    return f"chunk-{name}-{start:09d}-{stop:09d}"


def point_function(p: SweepPlan, ctrl: Any, params: Any):
    """``point(row, seed) -> dict`` of one run's metrics and status (traced under the batch runner)."""
    import jax

    from ..analysis.metrics import from_accumulators
    from ..simulate import simulate

    targets, world, ref, x0, n_steps, options = p.targets, p.world, p.reference, p.config.x0, p.n_steps, p.options

    def point(row, seed):
        w, prm, r, x = apply_point(targets, row, world, params, ref, x0)
        res = simulate(ctrl, prm, w, r, jax.random.PRNGKey(seed), n_steps=n_steps, x0=x, options=options,
                       allow_unstable=True)
        return {**from_accumulators(res.acc)._asdict(), "status_code": res.status.code, "status_step": res.status.step}

    return point


_RUNNERS: dict[str, Any] = {}
_MAX_RUNNERS = 8


def runner(p: SweepPlan, name: str, ctrl: Any, params: Any):
    """The compiled, sharded chunk function of one controller and whether it was compiled now.

    Cached on everything it depends on except the design values, so a second
    sweep with the same structure and new values does not recompile.
    """
    import jax

    from ..batch import Sharded, group_size

    blob = {**_blob(p, name, params), "ctrl": repr(ctrl), "chunk": p.chunk_size,
            "devices": [str(d) for d in jax.devices()], "group": group_size()}
    key = _hash(blob)
    if key in _RUNNERS:
        return _RUNNERS[key], False
    dtype = np.float64 if p.config.dtype == "float64" else np.float32
    r = Sharded(point_function(p, ctrl, params), [(dtype, (len(p.targets),)), (np.int32, ())], p.chunk_size)
    if len(_RUNNERS) >= _MAX_RUNNERS:
        _RUNNERS.pop(next(iter(_RUNNERS)))
    _RUNNERS[key] = r
    return r, True


def chunk_path(out: Path, name: str, start: int, stop: int) -> Path:
    return out / "chunks" / f"{name}-{start:09d}-{stop:09d}.npz"


def load_chunk(path: Path, fp: str, n: int) -> dict[str, np.ndarray] | None:
    """A chunk file's results if its fingerprint and length match and it holds every metric of
    :data:`METRIC_FIELDS`, else ``None`` (torn, foreign, or written before a metric existed: recompute)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["fingerprint"]) != fp or len(z["status_code"]) != n or not set(METRIC_FIELDS) <= set(z.files):
                return None
            return {k: z[k] for k in z.files if k != "fingerprint"}
    except Exception:
        return None


def _placeholder(n: int) -> dict[str, np.ndarray]:
    """Results of a chunk another process loaded (multi-host resume; only process 0 writes)."""
    out = {m: np.full(n, np.nan) for m in METRIC_FIELDS}
    return {**out, "status_code": np.full(n, -1, np.int32), "status_step": np.full(n, -1, np.int32)}


@dataclasses.dataclass
class SweepResult:
    """Result of :func:`run_sweep`.

    Attributes:
      table: the point table (:func:`jaxforce.sweep.point_table`), one row per (controller, point).
      summary: per-controller statistics (:func:`jaxforce.sweep.summarize`).
      plan: the :class:`SweepPlan` that ran.
      n_computed, n_reused: chunks computed now and reused from the output folder.
      compile_s: compile time, s (all controllers); run_s: evaluation time, s.
      memory: XLA's memory analysis of the compiled chunk, bytes.
      out_dir: the output folder (``None``: nothing written).
      n_simulated: runs computed now.
      files: files written.
    """

    table: dict[str, np.ndarray]
    summary: dict
    plan: SweepPlan
    n_computed: int
    n_reused: int
    compile_s: float
    run_s: float
    memory: dict
    out_dir: Path | None
    n_simulated: int = 0
    files: list = dataclasses.field(default_factory=list)

    @property
    def throughput(self) -> float:
        """Simulations per second of evaluation time (computed chunks only, compile excluded)."""
        return self.n_simulated / self.run_s if self.run_s > 0 else float("nan")


def _progress(enabled: bool, total: int, desc: str):
    if enabled:
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, unit="sim", dynamic_ncols=True)

    class _Null:
        def update(self, n): ...
        def set_postfix_str(self, s): ...
        def close(self): ...

    return _Null()


def _resumable(out: Path, name: str, fp: str, bounds, rd: RunDir | None = None) -> dict[int, dict]:
    import jax

    def ok(s: int, e: int) -> bool:  # with a run folder: recorded there as well
        return rd is None or rd.part_ok(part_name(name, s, e), fp)

    done = {s: got for s, e in bounds
            if ok(s, e) and (got := load_chunk(chunk_path(out, name, s, e), fp, e - s)) is not None}
    if jax.process_count() > 1:
        # Process 0 decides, so that every process skips the same chunks; a process that
        # cannot see a skipped chunk's file holds placeholders (only process 0 writes).
        from jax.experimental import multihost_utils

        flags = np.asarray(multihost_utils.broadcast_one_to_all(np.array([s in done for s, _ in bounds])))
        done = {s: done.get(s) or _placeholder(e - s) for (s, e), f in zip(bounds, flags) if f}
    return done


def run_sweep(config: SweepConfig | SweepPlan, out_dir: str | os.PathLike | RunDir | None = None, *,
              resume: bool = True, progress: bool = True, write_outputs: bool = True) -> SweepResult:
    """Run a sweep chunk by chunk.

    Args:
      config: a :class:`SweepConfig` (validated by :func:`plan`) or a plan.
      out_dir: folder for chunk files and outputs (:func:`jaxforce.sweep.write_outputs_to`);
        ``None`` keeps everything in memory. A :class:`jaxforce.rundir.RunDir` prepared with
        :func:`run_record` of this plan records every chunk and the outputs as its parts.
      resume: reuse chunk files of the same sweep found in ``out_dir`` (with a ``RunDir``: the
        chunks it records; whether it continues an earlier run was decided by ``prepare``).
      progress: a tqdm bar per controller with throughput.
      write_outputs: write table, summary, plots and manifest (chunks are
        always written when ``out_dir`` is given).
    """
    import jax

    from ..io import ensure_writable_dir
    from .files import write_outputs_to
    from .summary import summarize
    from .table import point_table

    p = config if isinstance(config, SweepPlan) else plan(config)
    lead = jax.process_index() == 0
    rd = out_dir if isinstance(out_dir, RunDir) else None
    out = rd.path if rd is not None else ensure_writable_dir(out_dir) if out_dir is not None else None
    design, B = p.design, p.chunk_size
    bounds = [(s, min(s + B, design.n)) for s in range(0, design.n, B)]
    results: dict[str, dict[str, np.ndarray]] = {}
    n_comp = n_reuse = n_sim = 0
    compile_s = run_s = 0.0
    mem: dict = {}
    for name, ctrl, params in p.controllers:
        fp = fingerprint(p, name, params)
        done = _resumable(out, name, fp, bounds, rd) if out is not None and (resume or rd is not None) else {}
        run = None
        parts = []
        bar = _progress(progress and lead, total=design.n, desc=f"sweep {name}")
        for s, e in bounds:
            if s in done:
                parts.append(done[s])
                n_reuse += 1
                bar.update(e - s)
                continue
            if run is None:
                run, fresh = runner(p, name, ctrl, params)
                compile_s += run.compile_s if fresh else 0.0
                mem = run.memory
            rows, seeds = design.values[s:e], design.seeds[s:e]
            pad = B - (e - s)
            if pad:  # repeat the last point: valid parameters, same compiled shape
                rows = np.concatenate([rows, np.repeat(rows[-1:], pad, axis=0)])
                seeds = np.concatenate([seeds, np.repeat(seeds[-1:], pad)])
            t0 = time.perf_counter()
            res = {k: v[: e - s] for k, v in run(rows, seeds).items()}
            run_s += time.perf_counter() - t0
            if out is not None and lead:
                atomic_savez(chunk_path(out, name, s, e), **res, fingerprint=np.array(fp))
                if rd is not None:  # recorded after the atomic write: a kill in between recomputes it
                    rd = rd.mark_part(part_name(name, s, e), fp, [chunk_path(out, name, s, e)])
            parts.append(res)
            n_comp += 1
            n_sim += e - s
            bar.update(e - s)
            if run_s > 0:
                bar.set_postfix_str(f"{n_sim / run_s:.0f} sim/s")
        bar.close()
        results[name] = {k: np.concatenate([q[k] for q in parts]) for k in parts[0]}
    table = point_table(p, results)
    summary = summarize(table, p.config.metric, p.config.threshold, p.config.cvar_alpha,
                        by=tuple(a.name for a in p.config.grid))
    r = SweepResult(table, summary, p, n_comp, n_reuse, compile_s, run_s, mem, out, n_sim)
    if out is not None and write_outputs and lead:
        r.files = write_outputs_to(r, out)
        if rd is not None:  # the tables and figures derive from the chunks: an earlier metric's plot goes
            rd.drop_stale("outputs", r.files)
            rd.mark_part("outputs", config_fingerprint({"run": rd.fingerprint, **p.config.as_dict()}), r.files)
    return r
