"""Gradient estimators against pycma at equal simulations: training and held-out objective vs simulations used.

    python -m tuning.compare --out runs/compare                     # paper, robust, highdim; 5 seeds, the configs' budgets
    python -m tuning.compare --problems paper,robust --seeds 5 --budget 1080 --out tuning/results/compare
    python -m tuning.compare --problems paper --seeds 2 --budget 108 --methods pathwise,cmaes --out /tmp/c  # smoke
    python -m tuning.compare --problems robust --optimizer guard_scale=1 --out /tmp/c  # another [optimizer]
    python -m tuning.compare --merge A/compare.json B/compare.json --out tuning/results/compare  # parallel parts
    python -m tuning.compare --methods pathwise,cmaes --train-objective maxae=pnorm --train-objective p=16 \
        --out tuning/results/compare_pnorm                          # gradients on a surrogate, scored on the true J

Problems (``tuning/configs/compare/*.toml``: the shipped configs' tuned parameters and scenario kinds at a
reduced scale, with their own noise and membrane seeds; held-out sets disjoint from training):
``paper`` (6-D), ``robust`` (6-D, log objective over sampled membranes), ``highdim`` (117 scalars); and,
only when asked for, ``robust_other`` (``robust`` on other membranes and noise: a check that the settings
chosen on ``robust`` carry over).
Methods: every gradient estimator of :mod:`tuning.estimators`, the default ``auto`` (:mod:`tuning.auto`: it
resolves per problem to one of them, and where that one is in the study the same run is reported for
both, marked ``same_run_as``), and pycma's CMA-ES (``cmaes``), each
with ``budget`` simulations (scenario runs) per run: a gradient method runs
``budget // sims_per_step`` steps (the guard's forward batch counted), pycma whole generations of its
default population. The seeds (``--first-seed`` .. ``--first-seed + seeds - 1``, from 0 by default) drive
minibatches, sensor-noise resampling, smoothing offsets and pycma's sampling; all seeds of a gradient
method are tuned at once (:class:`tuning.optimize.BatchedTuner`). The loss guard is on as configured;
the stability certificate is not applied (pycma has none either; ``jaxforce tune`` applies both).

Writes ``compare.json`` (every curve and per-seed value, the configs, seeds, versions via
:func:`jaxforce.io.manifest`), ``compare.md`` (tables, targets) and ``compare.png``, after every problem.
An ``--out`` holding another study's ``compare.json`` (other problems, methods, seeds, budget,
``--optimizer`` or ``--train-objective``) is refused unless ``--force``; a rerun of the same study keeps
the problems that file has complete and runs the others (``--force`` recomputes them all). ``--merge``
takes files of one study with disjoint problems, and no study flag.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import statistics
import sys
import time
from pathlib import Path

from .compare_report import _iqr, markdown, plot  # noqa: F401 (the report; re-exported)
from .config import ESTIMATORS

PROBLEMS = {"paper": "tuning/configs/compare/paper.toml", "robust": "tuning/configs/compare/robust.toml",
            "highdim": "tuning/configs/compare/highdim.toml",
            # not run by default: the robust problem on other tissue and noise (a check of its settings)
            "robust_other": "tuning/configs/compare/robust_other.toml"}
DEFAULT_PROBLEMS = ("paper", "robust", "highdim")
GRADIENT_METHODS = ESTIMATORS
METHODS = GRADIENT_METHODS + ("cmaes",)
# Samples per scenario and step of each sampling estimator (zero_order / alpha_order: antithetic pairs).
SAMPLES = {"smoothing": 4, "trimmed": 4, "alpha_order": 2, "zero_order": 2}
N_EVAL = 12  # evaluation points per gradient run (plus the start and the end)


def _q(vals):
    import numpy as np

    v = np.asarray(vals, dtype=float)
    return {"median": float(np.median(v)), "q25": float(np.percentile(v, 25)), "q75": float(np.percentile(v, 75)),
            "per_seed": v.tolist()}


def _time_pair(fwd, grad, args, rounds=21):
    """Wall times (s) of ``fwd`` and ``grad`` and their ratio, each as :func:`_q` over ``rounds`` rounds.

    The two are timed in alternating rounds so that load drifting on a shared machine affects both
    alike; the ratio is taken within each round. The calls take tens of milliseconds, so single
    timings are noisy: the interquartile range says how much."""
    import jax

    jax.block_until_ready(fwd(*args))
    jax.block_until_ready(grad(*args))
    tf, tg = [], []
    for _ in range(rounds):
        for fn, ts in ((fwd, tf), (grad, tg)):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            ts.append(time.perf_counter() - t0)
    return _q(tf), _q(tg), _q([g / f for f, g in zip(tf, tg)])


def _override(items: list[str], cls, flag: str, reserved: dict | None = None):
    """``KEY=VALUE`` strings of ``flag`` -> a function replacing those fields of a ``cls`` dataclass.

    ``reserved``: field -> the option that sets it instead. Raises :class:`jaxforce.ParameterError` on an
    unknown or reserved field or a value of the wrong kind; the resulting config is checked by the caller,
    before anything compiles."""
    from jaxforce import ParameterError
    from jaxforce.validation import field_overrides

    changes = field_overrides(items, cls, flag)
    for k, other in (reserved or {}).items():
        if k in changes:
            raise ParameterError(f"{flag} {k}={changes[k]!r}: {k} is set by {other}; allowed: any other field")
    return lambda c: dataclasses.replace(c, **changes)


def train_objective_override(items: list[str]):
    """``--train-objective`` changes: a function replacing fields of an :class:`ObjectiveConfig`."""
    from .config import ObjectiveConfig

    return _override(items, ObjectiveConfig, "--train-objective")


def optimizer_override(items: list[str]):
    """``--optimizer`` changes: a function replacing fields of an :class:`OptimizerConfig` (the gradient
    methods' settings; ``estimator`` and ``iterations`` are set by ``--methods`` and ``--budget``)."""
    from .config import OptimizerConfig

    return _override(items, OptimizerConfig, "--optimizer", {"estimator": "--methods", "iterations": "--budget"})


def load_problem(path: str, optimizer=None):
    """The problem's tune config, with the ``--optimizer`` changes (:func:`optimizer_override`) applied."""
    from . import config as tconfig

    cfg = tconfig.load(path)
    return dataclasses.replace(cfg, optimizer=optimizer(cfg.optimizer)) if optimizer else cfg


def method_optimizer(cfg, method: str):
    """The problem's optimizer config with gradient estimator ``method`` (its :data:`SAMPLES`; the
    default smoothing of a sampling estimator, the problem's own for a deterministic one)."""
    from .config import DETERMINISTIC

    o = cfg.optimizer
    return dataclasses.replace(o, estimator=method, samples=SAMPLES.get(method, o.samples),
                               smoothing_start=o.smoothing_start if method in DETERMINISTIC else None,
                               smoothing_end=o.smoothing_end if method in DETERMINISTIC else None)


def check_budget(name: str, cfg, budget: int | None, methods: list[str]) -> None:
    """Refuse, before anything compiles, a budget smaller than one step of a requested method on problem
    ``name`` (pycma: one generation of its population over the training batch)."""
    from jaxforce import ParameterError

    from .config import build_reparam, count_scalars

    B = int(budget or cfg.baseline_budget())
    for m in methods:
        if m == "cmaes":
            need, what = cfg.generation_sims(count_scalars(build_reparam(cfg).init())), "one pycma generation"
        elif m == "auto":  # whichever it resolves to: the larger step is its rough branch's
            from .auto import rough_recipe

            need = rough_recipe(method_optimizer(cfg, m), cfg.batch_size()).sims_per_step(cfg.batch_size())
            what = "one auto step (its zero_order branch, tuning/auto.py)"
        else:
            need, what = method_optimizer(cfg, m).sims_per_step(cfg.batch_size()), f"one {m} step"
        if B < need:
            raise ParameterError(f"--budget = {B} simulations is smaller than {what} on problem {name!r} "
                                 f"({need} simulations); allowed: >= {need}")


def run_problem(name: str, path: str, seeds: list[int], budget: int | None, methods: list[str],
                progress: bool = True, train_objective=None, optimizer=None) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from . import auto
    from . import config as tconfig
    from .baseline import run_baseline
    from .config import count_scalars, uses_forward_mode
    from .objective import build_scenarios, make_objective, value_and_grad
    from .optimize import BatchedTuner, Tuner

    cfg = load_problem(path, optimizer)
    B = int(budget or cfg.baseline_budget())
    ctrl, _ = tconfig.start_params(cfg)
    rp = tconfig.build_reparam(cfg)
    train, _ = build_scenarios(cfg.train)
    heldout, _ = build_scenarios(cfg.heldout)
    tobj = make_objective(ctrl, rp, cfg.train, cfg.objective, checkpoint=True)
    # What the gradient methods optimise: the problem's objective, or a surrogate of it (every value
    # reported, pycma's included, is still the problem's own objective).
    gcfg = train_objective(cfg.objective) if train_objective else cfg.objective
    surrogate = gcfg != cfg.objective
    gobj = make_objective(ctrl, rp, cfg.train, gcfg, checkpoint=True) if surrogate else tobj
    hobj = make_objective(ctrl, rp, cfg.heldout, cfg.objective, checkpoint=False)
    z0 = rp.init()
    n = count_scalars(z0)
    S = len(seeds)
    stack = lambda zs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *zs)
    ev_tr = jax.jit(jax.vmap(lambda z: tobj.loss(z, train, 0.0)[0]))
    ev_ho = jax.jit(jax.vmap(lambda z: hobj.loss(z, heldout, 0.0)[0]))
    ev = lambda zs: (np.asarray(ev_tr(stack(zs)), float).tolist(), np.asarray(ev_ho(stack(zs)), float).tolist())
    start_tr, start_ho = ev([z0])
    out = {"config": cfg.as_dict(), "config_path": path, "budget": B, "n_scalars": n, "n_train": train.size,
           "n_heldout": heldout.size, "start": {"train": start_tr[0], "heldout": start_ho[0]}, "methods": {},
           "gradient_objective": dataclasses.asdict(gcfg) if surrogate else None}
    # Cost: one forward pass of the training batch (S copies, as the batched steps run), and the pathwise
    # gradient in the tuner's mode for this dimension.
    forward = uses_forward_mode(cfg.optimizer, n)
    trains = stack([train] * S)
    b0 = jnp.asarray(cfg.optimizer.boundary_start, jnp.result_type(float))
    fwd = jax.jit(jax.vmap(lambda z, sc: tobj.loss(z, sc, b0)[0]))
    grad = jax.jit(jax.vmap(lambda z, sc: value_and_grad(lambda y: gobj.loss(y, sc, b0), forward)(z)[1]))
    zs0 = stack([z0] * S)
    q_fwd, q_grad, q_ratio = _time_pair(fwd, grad, (zs0, trains))
    t_fwd, ratio = q_fwd["median"], q_ratio["median"]
    out["cost"] = {"forward_batch_s": t_fwd, "pathwise_grad_s": q_grad["median"], "grad_ratio": ratio,
                   "grad_ratio_iqr": [q_ratio["q25"], q_ratio["q75"]], "timing_rounds": len(q_ratio["per_seed"]),
                   "grad_mode": "forward" if forward else "reverse (checkpointed)", "batch": f"{S} x {train.size}"}
    if progress:
        print(f"[{name}] {n} scalars, {train.size} train / {heldout.size} held-out scenarios, budget {B} sims; "
              f"pathwise gradient {ratio:.2f}x a forward pass ({out['cost']['grad_mode']})", flush=True)
    ran: dict = {}  # resolved optimizer config -> the method that ran it
    for m in sorted(methods, key=lambda m: m == "auto"):  # "auto" last, so that it finds the run it chose
        t0 = time.perf_counter()
        if m == "cmaes":
            res = {"sims": [], "train": [], "heldout": []}
            finals = []
            pop = cfg.baseline.population(n)
            gens = B // cfg.generation_sims(n)
            every = max(1, gens // N_EVAL)
            curves = []
            # the tuner's draws, which do not depend on its estimator: a named one spares "auto" its start probe
            draws = dataclasses.replace(cfg.optimizer, estimator="pathwise")
            for seed in seeds:
                batch_fn = Tuner(tobj, train, draws, seed).batch_stream()
                pts = [(0, z0)]
                cb = lambda g, d, pts=pts: pts.append((d["sims"], d["z"])) if (g % every == 0 or g == gens - 1) else None
                b = run_baseline(tobj, batch_fn, z0, method="cmaes", popsize=pop, sigma0=cfg.baseline.sigma0,
                                 budget=B, seed=seed, progress=False, callback=cb)
                assert b["sims"] <= B
                curves.append(pts)
                finals.append(b["sims"])
            res["sims"] = [p[0] for p in curves[0]]
            for k in range(len(res["sims"])):
                tr, ho = ev([c[k][1] for c in curves])
                res["train"].append(tr)
                res["heldout"].append(ho)
            info = {"popsize": pop, "generations": gens, "sims_per_step": cfg.generation_sims(n), "steps": gens,
                    "sims_used": finals}
        else:
            ocfg = method_optimizer(cfg, m)
            per = ocfg.sims_per_step(cfg.batch_size())
            iters = B // per
            if iters < 1:
                out["methods"][m] = {"error": f"budget {B} < one step ({per} sims)"}
                continue
            ocfg = dataclasses.replace(ocfg, iterations=iters)
            ocfg.check()
            ocfg, choice = auto.resolve(ocfg, gobj, train, z0, cfg.batch_size())
            per, iters = ocfg.sims_per_step(cfg.batch_size()), ocfg.iterations
            if ocfg in ran:  # "auto" chose a method of this study: the same run, not run twice
                same = ran[ocfg]
                out["methods"][m] = {**copy.deepcopy(out["methods"][same]), "same_run_as": same,
                                     "estimator_choice": choice}
                if progress:
                    print(f"[{name}] {m:<12} chose {ocfg.estimator}: the {same} run", flush=True)
                continue
            tu = Tuner(gobj, train, ocfg, 0)
            bt = BatchedTuner(tu, [train] * S)
            states = bt.init([z0] * S, seeds)
            every = max(1, iters // N_EVAL)
            res = {"sims": [], "train": [], "heldout": []}
            walls = []
            for it in range(iters + 1):
                if it % every == 0 or it == iters:
                    tr, ho = ev([s.z for s in states])
                    res["sims"].append(it * per)
                    res["train"].append(tr)
                    res["heldout"].append(ho)
                if it == iters:
                    break
                states = bt.step(states)
                walls.append(states[0].history[-1]["wall_s"] * S)  # the batched call's wall time
            t_step = statistics.median(walls[1:] if len(walls) > 1 else walls)  # the first one compiles
            info = {"sims_per_step": per, "steps": iters, "samples": ocfg.n_samples,
                    "sigma": [ocfg.sigma_start, ocfg.sigma_end],
                    "step_s": t_step, "step_cost_x_forward_batch": t_step / t_fwd,
                    "cost_per_sim_forward_equiv": t_step / t_fwd * cfg.batch_size() / per,
                    "skipped": [s.n_skipped for s in states],
                    "accepted": [sum(bool(r.get("accepted")) for r in s.history) for s in states]}
            if m == "alpha_order":
                info["alpha_mean"] = float(np.mean([r["alpha"] for s in states for r in s.history]))
                info["fallback_mean"] = float(np.mean([r["fallback"] for s in states for r in s.history]))
            if m == "windowed":
                info["windows"] = ocfg.windows
            if m == "trimmed":
                info["trimmed_mean"] = float(np.mean([r["trimmed"] for s in states for r in s.history]))
            if choice is not None:
                info["estimator_choice"] = choice
            ran[ocfg] = m
        res["final"] = {"train": _q(res["train"][-1]), "heldout": _q(res["heldout"][-1])}
        res.update(info)
        res["wall_s"] = time.perf_counter() - t0
        out["methods"][m] = res
        if progress:
            f = res["final"]
            print(f"[{name}] {m:<12} final train {f['train']['median']:.4g} [{f['train']['q25']:.4g}, "
                  f"{f['train']['q75']:.4g}]  held-out {f['heldout']['median']:.4g}  ({res['wall_s']:.0f} s)",
                  flush=True)
    return out


def _reach(res: dict, level: float) -> float:
    """Median over seeds of the first simulation count at which the training objective is <= level."""
    import numpy as np

    sims, tr = res["sims"], np.asarray(res["train"], float)  # (points, seeds)
    first = []
    for j in range(tr.shape[1]):
        hit = np.flatnonzero(tr[:, j] <= level)
        first.append(sims[hit[0]] if hit.size else math.inf)
    return float(np.median(first))


MAX_SEED = 2**31 - 1  # run seeds become PRNG keys and pycma seeds (32-bit)
BOOTSTRAP_DRAWS = 4000  # resamples of the seeds for the interval of a median's relative difference
BOOTSTRAP_LEVEL = 0.9


def relative_median_interval(a, b, draws: int = BOOTSTRAP_DRAWS, level: float = BOOTSTRAP_LEVEL,
                             seed: int = 0) -> list[float]:
    """Bootstrap interval of ``(median(a) - median(b)) / |median(b)|`` over paired seeds.

    ``a[i]`` and ``b[i]`` are two methods' final values on seed ``i`` (the same training draws: pycma
    shares the tuner's batch stream). The seeds are resampled with replacement, the same indices for
    both, ``draws`` times; the result is the central ``level`` interval ``[lo, hi]`` of the relative
    difference (percentile bootstrap, a fixed generator: the same data give the same interval). It
    says whether a median's gap to pycma is resolved by this many seeds: with 5 seeds the interval
    of the paper problem spans several per cent.
    """
    import numpy as np

    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1 or a.size < 2:
        raise ValueError(f"paired per-seed values of equal length >= 2 needed, got {a.shape} and {b.shape}")
    idx = np.random.default_rng(seed).integers(0, a.size, (draws, a.size))
    mb = np.median(b[idx], axis=1)
    d = (np.median(a[idx], axis=1) - mb) / np.abs(mb)
    return [float(v) for v in np.quantile(d, [(1 - level) / 2, (1 + level) / 2])]


def _targets(name: str, out: dict) -> None:
    ms = out["methods"]
    if "cmaes" not in ms:
        return
    cm = ms["cmaes"]["final"]
    rows = {}
    for m, r in ms.items():
        if m == "cmaes" or "final" not in r:
            continue
        f = r["final"]
        d_tr = (f["train"]["median"] - cm["train"]["median"]) / abs(cm["train"]["median"])
        d_ho = (f["heldout"]["median"] - cm["heldout"]["median"]) / abs(cm["heldout"]["median"])
        reach = _reach(r, cm["train"]["median"])
        row = {"rel_train": d_tr, "rel_heldout": d_ho, "reach_sims": reach}
        if len(f["train"].get("per_seed", ())) >= 2 and len(cm["train"].get("per_seed", ())) >= 2:
            row["ci_train"] = relative_median_interval(f["train"]["per_seed"], cm["train"]["per_seed"])
            row["ci_heldout"] = relative_median_interval(f["heldout"]["per_seed"], cm["heldout"]["per_seed"])
        if name == "highdim":
            row["met"] = bool(reach <= out["budget"] / 5 and f["heldout"]["median"] <= cm["heldout"]["median"])
        else:
            row["met"] = bool(d_tr <= 0.01 and d_ho <= 0.01)
        rows[m] = row
    out["targets"] = rows


# What makes two runs one study: a rerun of it into the same --out keeps its complete problems, --merge
# combines parts that agree on every field but the problems. Problems and methods are compared as sets.
STUDY_FIELDS = ("problems", "methods", "seeds", "budget", "optimizer", "train_objective")
NOT_RECORDED = "not recorded"  # a field that files written before it was recorded lack
RESULT_KEYS = ("problems", "meta", "manifest")
META_KEYS = ("command", "seeds", "wall_s", "load_start")
PROBLEM_KEYS = ("config", "budget", "n_scalars", "n_train", "n_heldout", "start", "cost", "methods")
# --merge takes these from its files: given with it, they would be ignored
MERGE_IGNORES = ("problems", "methods", "seeds", "first_seed", "budget", "train_objective", "optimizer")


def read_result(path, flag: str, allowed: str) -> dict:
    """A ``compare.json``, or :class:`ParameterError` (``flag``, the file, what is wrong, ``allowed``) when
    it is missing, not JSON or lacks a key that the tables and plots read."""
    from jaxforce import ParameterError

    p = Path(path)
    try:
        res = json.loads(p.read_text())
    except OSError as exc:
        raise ParameterError(f"{flag} {str(p)!r} cannot be read ({exc.strerror or exc}); allowed: {allowed}") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{flag} {str(p)!r} is not JSON ({exc}); allowed: {allowed}") from None
    missing = _missing_key(res)
    if missing:
        raise ParameterError(f"{flag} {str(p)!r} has no {missing}; allowed: {allowed}")
    return res


def _missing_key(res) -> str | None:
    """The first key of a compare.json that ``res`` lacks (dotted), or None."""
    if not isinstance(res, dict):
        return "JSON object at the top"
    for k in RESULT_KEYS:
        if not isinstance(res.get(k), dict):
            return repr(k)
    for k in META_KEYS:
        if k not in res["meta"]:
            return repr(f"meta.{k}")
    config = res["manifest"].get("config")
    if not isinstance(config, dict) or not isinstance(config.get("problems"), dict):
        return repr("manifest.config.problems")
    for name, p in res["problems"].items():
        for k in PROBLEM_KEYS:
            if not isinstance(p, dict) or k not in p:
                return repr(f"problems.{name}.{k}")
    return None


def study_of(config: dict) -> dict:
    """The :data:`STUDY_FIELDS` of a manifest's config (problems and methods sorted)."""
    s = {k: config.get(k, NOT_RECORDED) for k in STUDY_FIELDS}
    for k in ("problems", "methods"):
        if s[k] != NOT_RECORDED:
            s[k] = sorted(s[k])
    return s


def check_out(out: Path, config: dict, force: bool) -> dict | None:
    """Refuse an ``--out`` that is a file, and one whose ``compare.json`` is another study's (unless
    ``force``); return that file when it holds this study (its complete problems are kept), else None."""
    from jaxforce import ParameterError

    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out = {str(out)!r} is a file; allowed: a folder (new, or holding this study)")
    f = out / "compare.json"
    if force or not f.exists():
        return None
    old = read_result(f, "--out", "a folder without compare.json or with this study's, or --force to replace it")
    was, now = study_of(old["manifest"]["config"]), study_of(config)
    diff = "; ".join(f"{k} {was[k]} there, {now[k]} here" for k in STUDY_FIELDS if was[k] != now[k])
    if diff:
        raise ParameterError(f"--out = {str(out)!r} holds another study ({diff}); allowed: another --out, "
                             "the same study, or --force to replace it")
    return old


def writable(out: Path) -> Path:
    """``out``, created; :class:`ParameterError` naming ``--out`` when it cannot be created or written."""
    from jaxforce import ParameterError
    from jaxforce.io import ensure_writable_dir

    try:
        return ensure_writable_dir(out)
    except ParameterError as exc:
        raise ParameterError(f"--out = {str(out)!r}: {exc}; allowed: a folder this user can create and write") from None


def write_study(out: Path, res: dict) -> None:
    """OUT's three files of ``res``. The targets are made here, from each problem's runs, for every study
    written: a fresh run, a rerun keeping problems of an earlier file, or a merge, so that problems from
    files older than a target's fields (the interval) get them too."""
    from jaxforce.io import atomic_write_text, write_json

    for name, prob in res["problems"].items():
        _targets(name, prob)
    write_json(out / "compare.json", res)
    atomic_write_text(out / "compare.md", markdown(res))
    plot(res, out / "compare.png")


def check_parts(paths: list[str], parts: list[dict]) -> None:
    """Refuse ``--merge`` files of different studies (any :data:`STUDY_FIELDS` but the problems) or with a
    problem in common (the second would replace the first)."""
    from jaxforce import ParameterError

    same = [k for k in STUDY_FIELDS if k != "problems"]
    first = study_of(parts[0]["manifest"]["config"])
    for path, part in zip(paths[1:], parts[1:]):
        s = study_of(part["manifest"]["config"])
        for k in same:
            if s[k] != first[k]:
                raise ParameterError(f"--merge: {k} {first[k]} in {paths[0]!r}, {s[k]} in {path!r}; allowed: "
                                     f"files of one study (the same {', '.join(same)})")
    seen = {}
    for path, part in zip(paths, parts):
        for q in part["problems"]:
            if q in seen:
                raise ParameterError(f"--merge: problem {q!r} is in {seen[q]!r} and in {path!r}; allowed: files "
                                     "of disjoint problems")
            seen[q] = path


def merged(paths: list[str], parts: list[dict]) -> dict:
    """One study of the problems of ``parts`` (checked by :func:`check_parts`)."""
    res = {"problems": {}, "parts": []}
    for p, part in zip(paths, parts):
        res["problems"].update(part["problems"])
        res["parts"].append({"file": p, "meta": part["meta"], "manifest": part["manifest"]})
    m0 = parts[0]["meta"]
    res["meta"] = {"command": " ; ".join(part["meta"]["command"] for part in parts), "seeds": m0["seeds"],
                   "wall_s": max(part["meta"]["wall_s"] for part in parts),
                   "cpu_s": sum(part["meta"].get("cpu_s", 0.0) for part in parts),
                   "load_start": m0["load_start"], "load_end": max(part["meta"].get("load_end", 0) for part in parts),
                   "cpu_count": m0.get("cpu_count"),
                   "not_run": sorted({q for part in parts for q in part["meta"].get("not_run", [])}
                                     - set(res["problems"]))}
    asked = {q: v for part in parts for q, v in part["manifest"]["config"]["problems"].items()}
    res["manifest"] = dict(parts[0]["manifest"], config=dict(parts[0]["manifest"]["config"], problems=asked))
    return res


def merge(paths: list[str], out: Path, force: bool = False) -> int:
    """Combine the problems of several ``compare.json`` files of one study into ``out``."""
    from jaxforce import ParameterError

    parts = [read_result(p, "--merge", "compare.json files written by python -m tuning.compare") for p in paths]
    check_parts(paths, parts)
    res = merged(paths, parts)
    target = out / "compare.json"
    if not any(target.exists() and target.samefile(p) for p in paths):  # OUT's own file may be a part
        old = check_out(out, res["manifest"]["config"], force)
        lost = sorted(set(old["problems"]) - set(res["problems"])) if old else []
        if lost:
            raise ParameterError(f"--out = {str(out)!r} holds problems {lost} that the merged files lack; "
                                 f"allowed: name {target} in --merge too, or --force to replace it")
    write_study(writable(out), res)
    print(f"merged {len(parts)} studies into {out / 'compare.md'}")
    return 0


def main(argv=None) -> int:
    from jaxforce.cli.main import guarded

    return guarded("python -m tuning.compare", lambda: _main(argv))


def _parser():
    from jaxforce.validation import Parser  # usage errors in one line, exit code 2

    ap = Parser(prog="python -m tuning.compare", description=__doc__.splitlines()[0])
    # the study's defaults are applied in study_args: None says that a flag was not given (see --merge)
    ap.add_argument("--problems", default=None, help=f"comma-separated subset of {list(PROBLEMS)}, each at most "
                                                     f"once (default: {','.join(DEFAULT_PROBLEMS)})")
    ap.add_argument("--methods", default=None, help=f"comma-separated subset of {list(METHODS)}, each at most once "
                                                    "(default: all)")
    ap.add_argument("--seeds", type=int, default=None, help="number of run seeds (0 .. N-1), >= 1 (default: 5)")
    ap.add_argument("--first-seed", type=int, default=None, metavar="K",
                    help="run seeds K .. K+N-1 instead (default 0): check a setting chosen on seeds 0 .. N-1 "
                         "on seeds that did not choose it")
    ap.add_argument("--budget", type=int, default=None,
                    help="simulations per run (default: each problem config's baseline.budget)")
    ap.add_argument("--out", default="tuning/results/compare",
                    help="output folder (default tuning/results/compare, the committed study of record); one holding another study's compare.json is refused (see --force), one "
                         "holding this study's keeps the problems it completed")
    ap.add_argument("--force", action="store_true",
                    help="replace OUT's compare.json even when it is another study's, and recompute every problem")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    ap.add_argument("--train-objective", action="append", default=[], metavar="KEY=VALUE",
                    help="train the gradient methods on a surrogate: replace this field of each problem's "
                         "[objective] (repeatable, e.g. maxae=pnorm p=16); every reported value, pycma's "
                         "runs included, stays the problem's own objective")
    ap.add_argument("--optimizer", action="append", default=[], metavar="KEY=VALUE",
                    help="replace this field of each problem's [optimizer] for the gradient methods (repeatable, "
                         "e.g. guard_scale=1; booleans as true/false); pycma's settings are its [baseline], "
                         "but batch_size and resample_noise set the training draws, which pycma shares")
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                    help="only merge the problems of these compare.json files (runs of one study with disjoint "
                         "--problems, e.g. in parallel processes) into OUT's compare.json/md/png; takes no study "
                         "flag (--problems, --methods, --seeds, --first-seed, --budget, --train-objective, "
                         "--optimizer)")
    return ap


def refuse_study_flags(a) -> None:
    """``--merge`` takes the study from its files: refuse a study flag that it would ignore."""
    from jaxforce import ParameterError

    for k in MERGE_IGNORES:
        v = getattr(a, k)
        if v is not None and v != []:
            raise ParameterError(f"--{k.replace('_', '-')} = {v!r} with --merge, which takes the study from its "
                                 "files; allowed: --merge with only --out, --force and --quiet")


def names(text: str, allowed, flag: str) -> list[str]:
    """The comma-separated names of ``flag``: known ones, each once."""
    from jaxforce import ParameterError
    from jaxforce.validation import repeated

    got = [n for n in text.split(",") if n]
    if not got or any(n not in allowed for n in got):
        raise ParameterError(f"{flag} = {text!r}; allowed: a comma-separated subset of {list(allowed)}")
    twice = sorted(repeated(got))
    if twice:
        raise ParameterError(f"{flag} = {text!r} names {', '.join(twice)} more than once; allowed: each of "
                             f"{list(allowed)} at most once")
    return got


def study_args(a):
    """The checked study of the flags: ``(problems, methods, seeds, train_objective override, optimizer
    override)``; :class:`ParameterError` on bad input, before anything compiles."""
    from jaxforce import ParameterError

    probs = names(a.problems or ",".join(DEFAULT_PROBLEMS), PROBLEMS, "--problems")
    meths = names(a.methods or ",".join(METHODS), METHODS, "--methods")
    n_seeds = 5 if a.seeds is None else a.seeds
    if n_seeds < 1:
        raise ParameterError(f"--seeds = {n_seeds}; allowed: an integer >= 1")
    first = 0 if a.first_seed is None else a.first_seed
    if not 0 <= first <= MAX_SEED - n_seeds:
        raise ParameterError(f"--first-seed = {first}; allowed: an integer in [0, {MAX_SEED - n_seeds}] "
                             f"(with --seeds {n_seeds}, the last seed at most {MAX_SEED})")
    if a.budget is not None and a.budget < 1:
        raise ParameterError(f"--budget = {a.budget}; allowed: an integer >= 1 (simulations)")
    override = train_objective_override(a.train_objective) if a.train_objective else None
    opt_override = optimizer_override(a.optimizer) if a.optimizer else None
    for p in probs:
        cfg = load_problem(PROBLEMS[p], opt_override)
        cfg.optimizer.check()
        check_budget(p, cfg, a.budget, meths)
        if override:
            override(cfg.objective).check()
    return probs, meths, list(range(first, first + n_seeds)), override, opt_override


def _main(argv) -> int:
    a = _parser().parse_args(argv)
    if a.merge:
        refuse_study_flags(a)
        return merge(a.merge, Path(a.out), force=a.force)
    import jaxforce

    jaxforce.xla_env.apply(fast=True)
    import jax

    jax.config.update("jax_enable_x64", True)

    # every check before anything compiles
    probs, meths, seeds, override, opt_override = study_args(a)
    config = {"problems": {q: PROBLEMS[q] for q in probs}, "methods": meths, "seeds": seeds, "budget": a.budget,
              "samples": SAMPLES, "optimizer": a.optimizer, "train_objective": a.train_objective}
    out = Path(a.out)
    old = check_out(out, config, a.force)
    writable(out)
    cmd = "python -m tuning.compare " + " ".join(argv if argv is not None else sys.argv[1:])
    res = run_study(cmd.strip(), config, out, old, a.budget, progress=not a.quiet, train_objective=override,
                    optimizer=opt_override)
    print(f"wrote {out / 'compare.md'}, compare.json, compare.png ({res['meta']['wall_s'] / 60:.1f} min)")
    return 0


def run_study(cmd: str, config: dict, out: Path, old: dict | None, budget, progress: bool, train_objective,
              optimizer) -> dict:
    """Run the problems of ``config`` in turn, writing OUT's files after each (an interrupted study keeps
    the problems it finished); those complete in ``old`` (this study's earlier file) are kept, not rerun."""
    import os

    from jaxforce.io import manifest

    probs, seeds = list(config["problems"]), config["seeds"]
    kept = [p for p in probs if old and p in old["problems"]]
    t0, load = time.perf_counter(), os.getloadavg()[0]
    res = {"problems": {}}
    if kept:
        res["earlier"] = {k: old[k] for k in ("meta", "manifest", "earlier") if k in old}
    for i, p in enumerate(probs):
        if p in kept:
            print(f"[{p}] complete in {out / 'compare.json'} from an earlier run of this study: kept "
                  "(--force recomputes it)", flush=True)
            res["problems"][p] = old["problems"][p]
        else:
            res["problems"][p] = run_problem(p, PROBLEMS[p], seeds, budget, config["methods"], progress=progress,
                                             train_objective=train_objective, optimizer=optimizer)
        res["meta"] = {"command": cmd, "seeds": seeds, "wall_s": time.perf_counter() - t0,
                       "load_start": load, "load_end": os.getloadavg()[0], "cpu_count": os.cpu_count(),
                       "cpu_s": time.process_time(), "not_run": probs[i + 1:], "kept": kept}
        res["manifest"] = manifest(config, seeds[0])
        write_study(out, res)
    return res


if __name__ == "__main__":
    sys.exit(main())
