"""The oracle: every tissue point tuned for itself (the best error one gain set per point reaches).

``tune_points(controller, membranes, budget, seed)`` tunes one gain set per membrane with the tuning
package's batched per-scenario tuner (:func:`tuning.batched.tune_batched`: one compiled step
``vmap``-ped over the points) and evaluates each point's gains on that point's evaluation run. The
per-point problem is the box sample's run (0.5 Hz, 5 s, default world) with a training noise seed
other than the evaluation seed, so the oracle cannot fit the noise it is scored on. The tuned
parameters, bounds and transforms are those of ``tuning/configs/tissue_box_<controller>.toml``; the
start is the controller's robust box set when it exists (so the oracle's error is that of the
better of the start and the tuned point, chosen on the training run, never on the evaluation run).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from jaxforce import ParameterError
from jaxforce.world import gamma_from_a_hc

from ..shipped import locate
from .box import PASS_THRESHOLD

CONFIGS = Path("tuning/configs")
RESULTS = Path("tuning/results/tissue_box")
MAP_OBJECTIVE = dict(w_rmse=0.0, w_maxae=1.0, maxae="hard", aggregate="mean", transform="none", w_radius=0.0)
STATE_WORDS = 64  # float words of a run's carry (plant, filters, RBF weights, SMC gain; measured ~40) + margin


ROBUST_FILES = {"best": "best_params.json", "cmaes": "baseline_params.json", "gradient": "gradient_params.json"}
"""The sets a ``jaxforce tune`` run writes: the recommended (certified) one, the CMA-ES baseline's, the gradient tuner's."""


def robust_params_file(controller: str, which: str = "best") -> Path:
    if which not in ROBUST_FILES:
        raise ParameterError(f"tissue map: robust set = {which!r}; allowed: {sorted(ROBUST_FILES)}")
    return locate(RESULTS / controller / ROBUST_FILES[which])


def map_config(controller: str, *, iterations: int, freq: float, duration: float, world: str, train_seed: int,
               start: str | None = None):
    """The per-point :class:`tuning.TuneConfig`: the box config's tuned parameters and optimizer, one
    scenario per point (``freq``, ``duration``, ``world``, noise seed ``train_seed``), MaxAE alone."""
    from tuning.config import load

    path = locate(CONFIGS / f"tissue_box_{controller}.toml")
    if not path.exists():
        raise ParameterError(f"tissue map: controller = {controller!r} has no config {str(path)!r}; allowed: "
                             f"{sorted(p.stem[len('tissue_box_'):] for p in locate(CONFIGS).glob('tissue_box_*.toml'))}")
    if start is None:
        start = str(robust_params_file(controller)) if robust_params_file(controller).exists() else ""
    elif start in ROBUST_FILES:
        start = str(robust_params_file(controller, start)) if robust_params_file(controller, start).exists() else ""
    scen = {"world": world, "freqs": [float(freq)], "duration": float(duration), "membranes": ["single_layer"],
            "n_sampled": 0, "seeds": [int(train_seed)], "b_scale": [1.0], "m_scale": [1.0]}
    return load(path, {"start_params": start, "train": scen, "heldout": dict(scen),
                       "objective": MAP_OBJECTIVE, "optimizer": {"iterations": int(iterations), "guard": False,
                                                                 "eval_every": 0, "batch_size": 0},
                       "baseline": {"method": "none"}})


def bytes_per_problem(cfg) -> int:
    """Estimated memory of one point inside the batched tuning step, bytes.

    A point runs one scenario of ``n_steps`` control steps. Forward mode (few tuned scalars) carries
    one tangent per scalar beside the primal: ``(1 + n) x`` the sweep's per-run estimate
    (:func:`jaxforce.sweep.bytes_per_point`) plus the carries. Checkpointed reverse mode keeps
    one carry per step: ``n_steps x STATE_WORDS`` words.
    """
    from jaxforce.sweep import bytes_per_point

    from tuning.config import build_reparam, count_scalars, uses_forward_mode

    n = count_scalars(build_reparam(cfg).init())
    n_steps = int(round(cfg.train.duration / 1e-3))
    item = 8 if cfg.dtype == "float64" else 4
    per_run = bytes_per_point(n_steps, item)
    if uses_forward_mode(cfg.optimizer, n):
        return (1 + n) * (per_run + STATE_WORDS * item)
    return per_run + n_steps * STATE_WORDS * item


def plan_chunks(n_points: int, per_point: int, limit: float, too_large: str = "shrink") -> tuple[int, str | None]:
    """Points per batched tuning call that fit ``limit`` bytes; ``(chunk, note)``.

    ``too_large = "shrink"`` splits the map into chunks (a point's result does not depend on the
    batch it is tuned in) and says so; ``"refuse"`` raises :class:`jaxforce.ParameterError`.
    """
    if too_large not in ("shrink", "refuse"):
        raise ParameterError(f"tissue map: too_large = {too_large!r}; allowed: ['refuse', 'shrink']")
    if not (math.isfinite(limit) and limit > 0):
        raise ParameterError(f"tissue map: memory limit (--memory-limit) = {limit!r} bytes is outside the allowed "
                             "range: a finite number > 0")
    need = n_points * per_point
    if need <= limit:
        return n_points, None
    fit = int(limit // per_point)
    msg = (f"{n_points} points need about {need / 2**20:.0f} MiB in one batched tuning call "
           f"({per_point / 2**10:.0f} KiB per point) but the memory limit is {limit / 2**20:.3g} MiB")
    if fit < 1:  # not even one point: no chunking helps
        raise ParameterError(f"tissue map: {msg}, so not even one point fits; allowed: a memory limit of at least "
                             f"{per_point} bytes (one point)")
    if too_large == "refuse":
        raise ParameterError(f"tissue map: {msg}; allowed: at most {fit} points per call "
                             "(use --too-large shrink or a smaller design)")
    return fit, f"{msg}: tuned in chunks of {fit} points"


@dataclasses.dataclass(frozen=True)
class PointsResult:
    """Per point (arrays of shape ``(N,)``; ``params`` a list of N parameter pytrees).

    Attributes:
      params: the oracle's gain set per point (the tuned point, or the start where that is better
        on the training run).
      maxae: the oracle's MaxAE on the evaluation run, N (``inf`` where that run is not ok).
      start_maxae: the start's MaxAE on the evaluation run, N.
      train_tuned: the training objective (MaxAE, mN) of the best candidate other than the start
        (the tuned point and the ``also`` sets); train_start: the start's.
      status: the evaluation run's status code at the oracle's point.
      gains: the tuned scalars of ``params`` as columns, ``{path: (N,) array}`` (the box config's
        ``tune.params``): what a gain schedule over the tissue would interpolate.
    """

    params: list
    maxae: np.ndarray
    start_maxae: np.ndarray
    train_tuned: np.ndarray
    train_start: np.ndarray
    status: np.ndarray
    notes: tuple = ()
    gains: dict = dataclasses.field(default_factory=dict)


def gain_columns(rp, params: list) -> dict:
    """``{path: (N,) array}``: the value of each scalar that ``rp`` tunes, in each of the ``N`` pytrees."""
    from jaxforce.paths import get_path

    return {s.path: np.array([float(np.asarray(get_path(p, s.path))) for p in params]) for s in rp.specs
            if np.size(get_path(params[0], s.path)) == 1} if params else {}


def _evaluate(cfg, zs: list, membranes: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """MaxAE (N) and status code of point ``i`` at ``zs[i]`` on its evaluation run (noise ``seed``)."""
    import jax
    import jax.numpy as jnp

    from jaxforce.batch import batch_mesh, pad_batch, shard_runs

    from tuning.batched import scenarios_for_membrane
    from tuning.config import build_reparam, start_params
    from tuning.objective import ObjectiveConfig, make_objective

    ctrl, _ = start_params(cfg)
    rp = build_reparam(cfg)
    sc_cfg = dataclasses.replace(cfg.train, seeds=(int(seed),))
    obj = make_objective(ctrl, rp, sc_cfg, ObjectiveConfig(**MAP_OBJECTIVE), checkpoint=False)
    scs = [scenarios_for_membrane(sc_cfg, *map(float, m)) for m in membranes]
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *xs)
    mesh = batch_mesh()
    (z_b, sc_b), n = pad_batch((stack(zs), stack(scs)), mesh.size)
    per = jax.device_get(shard_runs(lambda z, sc: obj.loss(z, sc, 0.0)[1], mesh=mesh)(z_b, sc_b))
    per = jax.tree_util.tree_map(lambda a: a[:n], per)
    code = np.asarray(per.code)[:, 0]
    m = np.asarray(per.maxae, dtype=float)[:, 0]
    return np.where(code == 0, m, np.inf), code


def _load_set(cfg, f: str):
    """A candidate parameter set: a parameter file, or ``"defaults"``."""
    import jaxforce
    from jaxforce.io import load_params

    if f == "defaults":
        return jaxforce.controller(cfg.controller).default_params()
    return load_params(f, expect=cfg.controller)[1]


def check_membranes(membranes) -> np.ndarray:
    a = np.asarray(membranes, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or not len(a) or not np.all(np.isfinite(a)):
        raise ParameterError(f"tune_points: membranes has shape {np.shape(membranes)}; allowed: (N >= 1, 3) finite "
                             "rows (lam N/m^nu, gamma N s/m^(nu+1), nu)")
    return a


def tune_points(controller: str, membranes, budget: int, seed: int, *, freq: float = 0.5, duration: float = 5.0,
                world: str = "default", start: str | None = None, also: Sequence[str] = (),
                memory_limit: float | None = None, too_large: str = "shrink", progress: bool = False) -> PointsResult:
    """Tune one gain set per membrane (the oracle) and score it on the point's own evaluation run.

    Args:
      controller: registered controller with a ``tuning/configs/tissue_box_<controller>.toml``.
      membranes: ``(N, 3)`` rows ``(lam N/m^nu, gamma N s/m^(nu+1), nu)``.
      budget: gradient iterations per point (each costs ``optimizer.sims_per_step(1)`` runs).
      seed: evaluation noise seed (the box sample's); training uses ``seed + 1``.
      start: parameter file to start from (default: the robust box set, else the defaults).
      also: further candidate sets (parameter files; ``"defaults"``: the shipped defaults), scored on
        every point's training run beside the start and the tuned point (a cheap multi-start:
        one forward run per point and candidate).
      memory_limit: bytes one batched call may use (default: half the available memory).
      too_large: ``shrink`` (chunks of points) or ``refuse`` a design that does not fit.

    Returns:
      :class:`PointsResult`.
    """
    from jaxforce.sweep import available_memory

    from tuning.batched import tune_batched

    mem = check_membranes(membranes)
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or not 1 <= budget <= 10000:
        raise ParameterError(f"tune_points: budget = {budget!r}; allowed: an integer in [1, 10000] (iterations)")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**31 - 1:
        raise ParameterError(f"tune_points: seed = {seed!r}; allowed: an integer in [0, 2^31 - 2]")
    cfg = map_config(controller, iterations=int(budget), freq=freq, duration=duration, world=world,
                     train_seed=int(seed) + 1, start=start)
    limit = available_memory() if memory_limit is None else float(memory_limit)
    chunk, note = plan_chunks(len(mem), bytes_per_problem(cfg), limit, too_large)
    parts = []
    for s in range(0, len(mem), chunk):
        rows = mem[s:s + chunk]
        pad = chunk - len(rows) if len(mem) > chunk else 0  # same shape for every chunk: one compile
        rows_p = np.concatenate([rows, np.repeat(rows[-1:], pad, axis=0)]) if pad else rows
        res = tune_batched(cfg, [tuple(r) for r in rows_p], progress=progress)[: len(rows)]
        parts += res
    tuned = np.array([r["objective"] for r in parts])
    start_j = np.array([r["start_objective"] for r in parts])
    from tuning import certify
    from tuning.config import build_reparam

    rp = build_reparam(cfg)
    z0 = rp.init()
    cands = [[r["z"] for r in parts], [z0] * len(mem)]
    scores = [np.where(np.isfinite(tuned), tuned, np.inf), start_j]
    for f in also:
        z = rp.init(_load_set(cfg, f))
        cands.append([z] * len(mem))
        m_tr, _ = _evaluate(cfg, cands[-1], mem, cfg.train.seeds[0])
        scores.append(m_tr * 1e3)  # the training objective is MaxAE in mN
    best = np.argmin(np.stack(scores), axis=0)  # ties keep the earlier candidate (tuned, then start)
    zs = [cands[b][i] for i, b in enumerate(best)]
    maxae, code = _evaluate(cfg, zs, mem, seed)
    start_maxae, _ = _evaluate(cfg, [z0] * len(mem), mem, seed)
    params = [certify.exact(rp.to_params(z)) for z in zs]
    notes = ((note,) if note else ()) + (f"candidates per point: tuned, start, {', '.join(also)}; picked "
                                         f"{np.bincount(best, minlength=len(cands)).tolist()}",) * bool(also)
    tuned = np.min(np.stack(scores)[[0] + list(range(2, len(scores)))], axis=0)
    return PointsResult(params, maxae, start_maxae, tuned, start_j, code, notes, gain_columns(rp, params))


def pass_rate(maxae: np.ndarray) -> float:
    m = np.asarray(maxae, dtype=float)
    return float(np.mean(np.nan_to_num(m, nan=math.inf) <= PASS_THRESHOLD)) if m.size else math.nan


def membranes_of_design(names: Sequence[str], values: np.ndarray, nu_default: float = 1.5) -> np.ndarray:
    """``(N, 3)`` membranes ``(lam, gamma = 1.5 a_hc lam, nu)`` of a sweep design over the tissue axes."""
    col = {n: values[:, j] for j, n in enumerate(names)}
    missing = {"membrane.lam", "membrane.a_hc"} - set(col)
    if missing:
        raise ParameterError(f"tissue map: the design needs axes {sorted(missing)}; it has {list(names)}")
    lam, a = col["membrane.lam"], col["membrane.a_hc"]
    nu = col.get("membrane.nu", np.full(len(lam), nu_default))
    return np.stack([lam, gamma_from_a_hc(a, lam), nu], axis=1)
