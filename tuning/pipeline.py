"""One tuning run end to end: config -> gradient tuner (checkpointed) -> derivative-free baseline ->
certification (stability, exact sign, held-out scenarios) -> report files.

``tuning.cli`` parses arguments and calls :func:`run_config` / :func:`check_grad`.
"""

from __future__ import annotations

import json

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxforce
from jaxforce import ParameterError
from jaxforce.io import manifest, save_params

from . import certify as cert
from . import auto, gradcheck, report
from .baseline import run_baseline
from .bench import FORWARD_MODE, reverse_mode
from .config import ZERO_ORDER, TuneConfig, build_reparam, count_scalars, start_params, uses_forward_mode
from .objective import Objective, build_scenarios, make_objective
from .optimize import Tuner, fingerprint, load_checkpoint, run_record, save_checkpoint
from .shipped import locate

CHECKPOINT = "checkpoint.npz"


@dataclasses.dataclass
class Setup:
    cfg: TuneConfig
    ctrl: Any
    params0: Any
    reparam: Any
    train_obj: Objective
    heldout_obj: Objective
    train: Any
    heldout: Any
    train_mems: Any
    heldout_mems: Any
    tuner: Tuner
    eval_train: Any
    violation: Any = None  # z -> the certificate's violation on the training worlds, in the run's dtype


def setup(cfg: TuneConfig) -> Setup:
    """Build everything (Python-time checks already passed in :func:`tuning.config.check`)."""
    ctrl, params0 = start_params(cfg)
    rp = build_reparam(cfg)
    train, train_mems = build_scenarios(cfg.train)
    heldout, heldout_mems = build_scenarios(cfg.heldout)
    rmax = cfg.optimizer.radius_max
    train_obj = make_objective(ctrl, rp, cfg.train, cfg.objective, checkpoint=True, radius_max=rmax)
    heldout_obj = make_objective(ctrl, rp, cfg.heldout, cfg.objective, checkpoint=False, radius_max=rmax)
    ev = jax.jit(lambda z, sc: train_obj.loss(z, sc, 0.0)[0])
    eval_train = lambda z: float(ev(z, train))
    world = train_obj.world

    def violation(z) -> float:
        """The guard's certificate (the nominal report, and the radius on every training world): 0 when
        certified, else how far from it (:func:`tuning.certify.violation`)."""
        p = cert.exact(rp.to_params(z))
        return cert.violation(cert.stability(ctrl, p, world), rmax, [cert.scenario_radii(train_obj, p, train)])

    # In float32 the stability report is not reliable (Lyapunov residual above its 1e-6 tolerance,
    # sampled-loop radii ~1 from round-off), so the guard uses the loss alone there.
    use_cert = bool(jax.config.jax_enable_x64)
    tuner = Tuner(train_obj, train, cfg.optimizer, cfg.seed, eval_fn=eval_train,
                  violation=violation if use_cert else None)
    return Setup(cfg, ctrl, params0, rp, train_obj, heldout_obj, train, heldout, train_mems, heldout_mems,
                 tuner, eval_train, violation)


def _scalar_values(rp, params) -> dict:
    out = {}
    for s in rp.specs:
        from .reparam import get_path

        v = np.asarray(get_path(params, s.path), dtype=float)
        out[s.path] = float(v) if v.size == 1 else v.tolist()
    return out


def _grad_norm_summary(history: list) -> dict:
    keys = history[0]["grad_norm"].keys()
    out = {}
    for k in keys:
        v = np.array([r["grad_norm"][k] for r in history], dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            out[k] = {"first": float(v[0]), "median": float(np.median(v)), "max": float(v.max()), "last": float(v[-1])}
    return out


SPIKE_RATIO = auto.ROUGH_RATIO
"""A step's gradient is a spike when its raw norm exceeds this many times the run's median ``|loss|``."""
SPIKE_SHARE = 0.1
"""Share of spiking steps from which the report suggests a sampling estimator."""


def gradient_spikes(history: list, estimator: str) -> dict | None:
    """How often a first-order estimator's raw gradient norm exceeded ``SPIKE_RATIO`` x the run's median ``|loss|``.

    The pathwise derivative through a limit-cycling or contact-losing loop is exact locally but
    1e2-1e20x the size of the loss's change over a step (docs/tuning.md). In the comparison study such
    objectives are where ``zero_order`` with a trust region matches pycma and ``pathwise`` stays near its
    start. Returns ``{"steps", "spikes", "ratio_max", "hint"}`` (``hint``: a sentence when at least
    ``SPIKE_SHARE`` of the steps spiked, else ``None``), or ``None`` for the zero-order and blended
    estimators (their estimates are not pathwise derivatives) and for runs without finite values."""
    if estimator in ZERO_ORDER:
        return None
    rows = [(r.get("grad_norm_total"), r.get("loss")) for r in history]
    rows = [(g, L) for g, L in rows if g is not None and L is not None and math.isfinite(g) and math.isfinite(L)]
    if not rows:
        return None
    scale = float(np.median([abs(L) for _, L in rows]))
    if not scale > 0:
        return None
    ratios = np.array([g for g, _ in rows]) / scale
    spikes = int(np.sum(ratios > SPIKE_RATIO))
    hint = None
    if spikes >= SPIKE_SHARE * len(rows):
        hint = (f"The {estimator} gradient spiked in {spikes} of {len(rows)} steps (raw norm above {SPIKE_RATIO:g}x the "
                f"median loss, up to {ratios.max():.3g}x). Such spikes typically come from training loops that "
                "limit-cycle or lose contact, where the pathwise derivative is exact locally but misleading; on "
                "such objectives try "
                "`--estimator zero_order --guard-scale 8` (docs/tuning.md, \"Trust region\").")
    return {"steps": len(rows), "spikes": spikes, "ratio_max": float(ratios.max()), "hint": hint}


def _bounds_hit(rp, z) -> dict:
    """Tuned scalars pinned at a bound: ``{path: (side, bound value)}``."""
    from .reparam import at_bound

    vals = rp.values(z)
    out = {}
    for sp in rp.specs:
        side = at_bound(sp, vals[sp.path])
        if side:
            out[sp.path] = (side, float(sp.lo if side == "lower" else sp.hi))
    return out


def check_grad(cfg: TuneConfig, n_scenarios: int = 2, h: float = 1e-4) -> dict:
    """Autodiff vs central differences at the start point, on the first ``n_scenarios`` training scenarios.

    Two checks: ``exact`` on the training world with the DAC and encoder
    quantisers removed (everything else kept: noise, delay, dead zone, friction),
    where the two must agree; ``as_trained`` on the training world itself with a
    coarse step (``100 h``), informative only (straight-through quantisers).
    """
    s = setup(cfg)
    sc = s.train.take(jnp.arange(min(n_scenarios, s.train.size)))
    w = s.train_obj.world
    smooth = w.replace(plant=w.plant.replace(drive=w.plant.drive.replace(dac_step=0.0)),
                       sensors=w.sensors.replace(encoder_res=0.0))
    z0 = s.reparam.init()
    b = cfg.optimizer.boundary_start
    return {
        "exact": gradcheck.check(dataclasses.replace(s.train_obj, world=smooth), z0, sc, b, h=h),
        "as_trained": gradcheck.check(s.train_obj, z0, sc, b, h=100 * h, rtol=0.1),
    }


def run_config(cfg: TuneConfig, out_dir: str | Path | None = None, *, resume: bool = False, force: bool = False,
               progress: bool = True, baseline: bool = True, stop_after: int | None = None, grad_check: bool = True,
               grad_cost_ratio: float | None = None) -> dict | None:
    """Tune, compare, certify and write the report; returns the report dict (None if stopped early).

    The output folder follows :mod:`jaxforce.rundir` (command ``tune``, config
    :func:`tuning.optimize.run_record`): ``resume`` continues the recorded
    ``checkpoint`` part of the same config (an error when there is none),
    ``force`` overwrites a folder with another config.
    """
    t_start = time.perf_counter()
    rd = prepare_run(out_dir or cfg.out_dir, cfg, force=force, resume=resume)
    out, ck, fp = rd.path, rd.path / CHECKPOINT, rd.fingerprint
    s = setup(cfg)
    z0 = s.reparam.init()
    if resume:
        st = load_checkpoint(ck, s.tuner, z0, fp)
        if progress:
            print(f"resuming from {ck} at iteration {st.iteration}")
    else:
        st = s.tuner.init(z0)
        # The payload is written atomically by the tuner; part_ok also needs the file, so a run killed
        # before its first checkpoint has nothing to resume.
        rd = rd.mark_part("checkpoint", fp, [CHECKPOINT])
    t0 = time.perf_counter()
    st = s.tuner.run(st, checkpoint_path=ck, every=cfg.checkpoint_every, fingerprint=fp, progress=progress,
                     stop_after=stop_after)
    if st.iteration < s.tuner.cfg.iterations:
        save_checkpoint(ck, st, fp)
        return None
    st = s.tuner.finish_eval(st)
    tune_s = time.perf_counter() - t0
    # Tuned point: the best (exact sign, full training set) of the final and the best-batch iterate among
    # those that pass the stability certificate on the training worlds; the start point if neither does.
    # float32: the same rule on the float32 verdicts, which certify nothing (the report says so).
    cands = {"final": st.z, "best_batch": st.best_z}
    exact_loss = {k: s.eval_train(v) for k, v in cands.items()}
    x64 = bool(jax.config.jax_enable_x64)
    verdict = s.tuner.violation_at if x64 else s.violation
    passes = {k: bool(verdict(v) == 0) for k, v in cands.items()}
    certified = {k: (passes[k] if x64 else None) for k in cands}
    ok = [k for k in cands if passes[k] and math.isfinite(exact_loss[k])]
    pick = min(ok, key=exact_loss.get) if ok else NO_CANDIDATE[x64]
    z_tuned = cands[pick] if ok else z0
    p_tuned = cert.exact(s.reparam.to_params(z_tuned))
    p_start = cert.exact(s.params0)

    comparison, base_params, base_s = None, None, 0.0
    if baseline and cfg.baseline.method != "none":
        t1 = time.perf_counter()
        b = run_baseline(s.train_obj, s.tuner.batch_stream(), z0, method=cfg.baseline.method,
                         popsize=cfg.baseline.population(count_scalars(z0)), sigma0=cfg.baseline.sigma0,
                         budget=cfg.baseline_budget(), seed=cfg.seed, eval_fn=s.eval_train, progress=progress)
        base_s = time.perf_counter() - t1
        base_params = cert.exact(s.reparam.to_params(b["z"]))

    t2 = time.perf_counter()
    world = s.train_obj.world
    certification = {"start": certify_point(s, p_start), "tuned": certify_point(s, p_tuned)}
    if base_params is not None:
        certification["baseline"] = certify_point(s, base_params)
    if base_params is not None:
        comparison = _compare(st, b, s.eval_train(z0), tune_s, grad_cost_ratio, picked=pick,
                              returned_loss=exact_loss.get(pick, s.eval_train(z0)),
                              base_ok=certification["baseline"]["certified"] is not False,
                              grad_ok=certification["tuned"]["certified"],
                              grad_heldout=certification["tuned"]["sets"]["heldout"]["loss"],
                              base_heldout=certification["baseline"]["sets"]["heldout"]["loss"],
                              check="stability certificate" if x64 else "float32 check (nothing is certified)")
    stab_table = jaxforce.stability_report(s.ctrl, p_tuned, world).table()
    gc = None
    if grad_check and jax.config.jax_enable_x64:
        gc = check_grad(cfg)
    certify_s = time.perf_counter() - t2

    # Recommended parameters: of the points that pass the certificate on the training and the held-out
    # worlds (float32: its float32 verdicts), the one with the lowest exact training objective among the
    # gradient tuner's, the baseline's and the start; the start if none passes (held-out objectives are
    # reported, never used to choose).
    recommended, usable = recommend(certification)
    chosen = {"start": p_start, "tuned": p_tuned, "baseline": base_params}[recommended]
    # every file says whether it is certified on the run's worlds (export refuses one that is not)
    worst = lambda w: {n: v["radius"]["max"] for n, v in certification[w]["sets"].items()}  # noqa: E731
    save_params(out / "gradient_params.json", s.ctrl.name, p_tuned, Ts=s.train_obj.world.Ts, tuned_by="jaxforce tune (gradient, Adam)",
                config=cfg.name, picked=pick, certified=certification["tuned"]["certified"], worst_radius=worst("tuned"))
    if base_params is not None:
        save_params(out / "baseline_params.json", s.ctrl.name, base_params, Ts=s.train_obj.world.Ts,
                    tuned_by=f"jaxforce tune (derivative-free baseline, {cfg.baseline.method})", config=cfg.name,
                    certified=certification["baseline"]["certified"], worst_radius=worst("baseline"))
    rec_cert = certification[recommended]
    save_params(out / "best_params.json", s.ctrl.name, chosen, Ts=s.train_obj.world.Ts, tuned_by=f"jaxforce tune (recommended: {recommended})",
                config=cfg.name, certified=rec_cert["certified"], worst_radius=worst(recommended))
    rep = {
        "name": cfg.name,
        "controller": s.ctrl.name,
        "tuned": s.reparam.names,
        "seed": cfg.seed,
        "dtype": cfg.dtype,
        "n_train": s.train.size,
        "n_heldout": s.heldout.size,
        "train_membranes": s.train_mems.names,
        "heldout_membranes": s.heldout_mems.names,
        "params_start": _scalar_values(s.reparam, p_start),
        "params_tuned": _scalar_values(s.reparam, p_tuned),
        "params_baseline": _scalar_values(s.reparam, base_params) if base_params is not None else None,
        "picked": pick,
        "recommended": recommended,
        "certification_note": certification_note(x64, bool(usable), cfg.optimizer.radius_max),
        "radius_max": cfg.optimizer.radius_max,
        "exact_train_loss": {"start": s.eval_train(z0), **exact_loss},
        "candidates_certified": certified,
        "candidates_pass": passes,
        "optimizer": {"iterations": st.iteration, "skipped": st.n_skipped, "sims": st.sims,
                      "traces": s.tuner.n_traces},
        "certification": certification,
        "comparison": comparison,
        "gradcheck": gc,
        "grad_norms": _grad_norm_summary(st.history),
        "gradient_spikes": gradient_spikes(st.history, s.tuner.cfg.estimator),
        "stability_table": stab_table,
        "timing": {"tune_s": tune_s, "baseline_s": base_s, "certify_s": certify_s,
                   "total_s": time.perf_counter() - t_start},
        "history": st.history,
        "clip_norm": cfg.optimizer.clip_norm,
        "clipped_steps": sum(bool(r.get("clipped")) for r in st.history),
        "estimator": s.tuner.cfg.estimator,
        "estimator_choice": s.tuner.estimator_choice,  # what "auto" chose, and why (tuning.auto.evidence)
        "bounds_hit": _bounds_hit(s.reparam, z_tuned),
        "manifest": manifest(cfg.as_dict(), cfg.seed, fingerprint=fp),
    }
    report.write(rep, out)
    rd.mark_part("results", fp, [f for f in RESULT_FILES if (out / f).exists()])
    return rep


NO_CANDIDATE = {True: "start (no certified candidate)", False: "start (no candidate passes the float32 check)"}
"""``picked`` when no gradient iterate passes the certificate on the training worlds, by ``x64``."""


def certify_point(s: Setup, params) -> dict:
    """:func:`tuning.certify.certify` of exact-sign ``params`` on the run's training and held-out worlds, with
    ``passes`` (:func:`set_verdicts`) and ``certified`` (``None`` in float32: its verdicts certify nothing)."""
    sets = {"train": (s.train_obj, s.train), "heldout": (s.heldout_obj, s.heldout)}
    rec = cert.certify(s.ctrl, params, s.train_obj.world, sets)
    rec["passes"] = set_verdicts(rec, s.cfg.optimizer.radius_max)
    rec["certified"] = rec["passes"]["both"] if jax.config.jax_enable_x64 else None
    return rec


def set_verdicts(record: dict, radius_max: float) -> dict:
    """The certificate of a :func:`tuning.certify.certify` record per scenario set and on all of them:
    ``{<set>: bool, ..., "both": bool}``; each set's verdict is the nominal report's verdicts and every
    sampled-loop radius (dimensionless) of that set's worlds <= ``radius_max``. Computed in the run's dtype."""
    out = {name: cert.certified(record["stability"], radius_max, [sset["radius"]])
           for name, sset in record["sets"].items()}
    out["both"] = cert.record_certified(record, radius_max)
    return out


def recommend(certification: dict) -> tuple[str, list]:
    """``(recommended point, points that pass)``: of the points whose record passes on every set
    (``record["passes"]["both"]``) with a finite training objective, the lowest training objective;
    ``"start"`` when none passes."""
    loss = {w: c["sets"]["train"]["loss"] for w, c in certification.items()}
    usable = [w for w, c in certification.items() if c["passes"]["both"] and math.isfinite(loss[w])]
    return (min(usable, key=loss.get) if usable else "start"), usable


def certification_note(x64: bool, any_pass: bool, radius_max: float) -> str | None:
    """The report's sentence on what was certified (None: a float64 run where some point is certified)."""
    if x64:
        return None if any_pass else (
            "No candidate (start, gradient tuner, baseline) passes the stability certificate on every training "
            "and held-out world: best_params.json is the START point, marked certified: false.")
    rule = ("The recommendation is the point that passes them on every training and held-out world with the "
            "lowest training objective" if any_pass else
            "No candidate (start, gradient tuner, baseline) passes them on every training and held-out world: "
            "best_params.json is the START point")
    return ("float32 run: NOTHING IS CERTIFIED. The certificate's checks (nominal report, sampled-loop radii "
            f"<= radius_max = {radius_max:g}) were evaluated in float32, where the radii agree with float64 to "
            f"about 6 digits, and choose the points by the float64 rule. {rule}; marked certified: null. The "
            "guard used the loss alone. Re-check in float64 (a float64 run, or `jaxforce simulate --params ...`) "
            "before using a point.")


# What a finished run writes next to its checkpoint (recorded in run.json: --force removes them).
RESULT_FILES = ("report.json", "report.md", "loss.png", "comparison.png", "before_after.png", "gradient_params.json",
                "baseline_params.json", "best_params.json")


def prepare_run(out_dir: str | Path, cfg: TuneConfig, *, force: bool = False, resume: bool = False,
                command: str = "tune"):
    """The run folder of a tuning run (:func:`jaxforce.rundir.prepare`, config :func:`run_record`), checked
    before anything compiles; with ``resume``, there must be a checkpoint of this config to continue."""
    from jaxforce import rundir

    rd = rundir.prepare(out_dir, run_record(cfg.as_dict()), command=command, force=force, resume=resume)
    if resume and not rd.part_ok("checkpoint", rd.fingerprint):
        raise ParameterError(f"--resume: nothing to resume in output folder {str(rd.path)!r} (no {CHECKPOINT} of "
                             "this config); drop --resume to start fresh, or give the --out folder of the "
                             "interrupted run")
    return rd


def _compare(st, b: dict, start_loss: float, tune_s: float, ratio: float | None, *, picked: str = "final",
             returned_loss: float | None = None, base_ok: bool = True, grad_ok: bool | None = None,
             grad_heldout: float | None = None, base_heldout: float | None = None,
             check: str = "stability certificate") -> dict:
    per_step = st.history[0]["sims"]  # the eval at iteration i is of the point before step i
    gs = [(r["iteration"] * per_step, r["eval_exact"]) for r in st.history if "eval_exact" in r]
    if not gs or gs[0][0] != 0:
        gs = [(0, start_loss)] + gs
    last = st.history[-1]
    if "eval_exact_final" in last:
        gs.append((st.sims, last["eval_exact_final"]))
    bs = [(0, start_loss)] + [(r["sims"], r["eval_exact"]) for r in b["history"] if "eval_exact" in r]
    no_point = picked.startswith("start")
    # The headline uses the point the tuner returns: the start when no iterate passed the certificate.
    g_final = start_loss if no_point else (returned_loss if returned_loss is not None else gs[-1][1])
    b_final = bs[-1][1]
    reach = None if no_point else next((n for n, v in gs if v <= b_final), None)
    factor = (b["sims"] / reach) if reach else (math.inf if reach == 0 else None)
    if no_point:
        moved = (f"; its last iterate, uncertified, reached {gs[-1][1]:.4g}" if len(gs) > 1 and gs[-1][1] != start_loss
                 else "")
        verdict = (f"No gradient iterate passed the {check}: the gradient tuner returns the START point "
                   f"(objective {start_loss:.4g}){moved}. The baseline ends at {b_final:.4g}. Target NOT met.")
    elif g_final < b_final and reach == 0:
        verdict = (f"At equal simulations the gradient tuner ends lower ({g_final:.4g} vs {b_final:.4g}); its start "
                   f"was already at or below the baseline's final objective, so the baseline's {b['sims']} "
                   "simulations did not reach the start point.")
    elif g_final < b_final and factor is not None and factor >= 5:
        verdict = (f"At equal simulations the gradient tuner ends lower ({g_final:.4g} vs {b_final:.4g}) and reaches "
                   f"the baseline's final objective after {reach} simulations, {factor:.1f}x fewer than the "
                   f"baseline's {b['sims']}: target met.")
    elif g_final < b_final:
        verdict = (f"At equal simulations the gradient tuner ends lower ({g_final:.4g} vs {b_final:.4g}), but it "
                   f"reaches the baseline's final objective after {reach} simulations, only "
                   f"{factor:.1f}x fewer than the baseline's {b['sims']}: the 5x target is NOT met "
                   "(the monitoring curve is sampled every eval_every steps, which bounds the factor from below).")
    else:
        verdict = (f"The gradient tuner does NOT beat the baseline at equal simulations ({g_final:.4g} vs "
                   f"{b_final:.4g}) and never reaches the baseline's final objective.")
    if not base_ok:
        verdict += " The baseline's final point FAILS the stability certificate and is not recommended"
        verdict += ("; the gradient tuner's point passes it, so the comparison is not like for like." if grad_ok else
                    "; so does the gradient tuner's point." if grad_ok is False else ".")
    if base_heldout is not None and grad_heldout is not None:
        better = "gradient tuner" if grad_heldout < base_heldout else "baseline"
        verdict += (f" On the held-out scenarios the {better} is better ({grad_heldout:.4g} for the gradient "
                    f"tuner vs {base_heldout:.4g}; the configured objective, not the arithmetic means of RMSE "
                    "and MaxAE, which the tables give).")
    return {"method": b["method"], "budget_sims": b.get("budget", st.sims), "grad_sims": st.sims,
            "base_sims": b["sims"], "grad_final": g_final, "base_final": b_final, "reach_sims": reach,
            "factor": factor, "picked": picked,
            "grad_wall_s": tune_s, "base_wall_s": b["wall_s"], "grad_cost_ratio": ratio if ratio else float("nan"),
            "grad_curve": {"sims": [n for n, _ in gs], "loss": [v for _, v in gs]},
            "base_curve": {"sims": [n for n, _ in bs], "loss": [v for _, v in bs]},
            "popsize": b["popsize"], "generations": b["generations"], "verdict": verdict}


def run_per_scenario(cfg: TuneConfig, out_dir: str | Path | None = None, *, by: str = "membrane",
                     progress: bool = True, force: bool = False) -> dict:
    """``jaxforce tune --per-scenario membrane``: one gain set per training membrane, tuned at once
    (:func:`tuning.batched.tune_batched`), each evaluated on its own membrane under the held-out
    frequencies and seeds; writes ``per_scenario.json``/``.md`` and ``params_<i>.json``."""
    from .batched import scenarios_for_membrane, split_by_membrane, tune_batched

    if by != "membrane":
        raise ParameterError(f"--per-scenario = {by!r}; allowed: ['membrane']")
    t0 = time.perf_counter()
    rd = prepare_run(out_dir or cfg.out_dir, cfg, force=force, command=f"tune --per-scenario {by}")
    out = rd.path
    problems, names = split_by_membrane(cfg.train)
    res = tune_batched(cfg, problems, progress=progress)
    ctrl, params0 = start_params(cfg)
    rp = build_reparam(cfg)
    ho_obj = make_objective(ctrl, rp, cfg.heldout, cfg.objective, checkpoint=False,
                            radius_max=cfg.optimizer.radius_max)
    rows = []
    for i, (r, sc, name) in enumerate(zip(res, problems, names)):
        lam, gamma, nu = (float(np.asarray(a)[0]) for a in (sc.lam, sc.gamma, sc.nu))
        ho = scenarios_for_membrane(cfg.heldout, lam, gamma, nu)
        world = ho_obj.world.replace(membrane=ho_obj.world.membrane.replace(lam=lam, gamma=gamma, nu=nu))
        stab = cert.stability(ctrl, r["params"], world)
        rows.append({"membrane": name, "lam": lam, "gamma": gamma, "nu": nu, "values": r["values"],
                     "train_start": r["start_objective"], "train_tuned": r["objective"], "picked": r["picked"],
                     "heldout_start": cert.evaluate(ho_obj, params0, ho)[0],
                     "heldout_tuned": cert.evaluate(ho_obj, r["params"], ho)[0],
                     "certified": cert.certified(stab, cfg.optimizer.radius_max,
                                                 [cert.scenario_radii(ho_obj, r["params"], ho)]), "sims": r["sims"],
                     "skipped": r["skipped"]})
        save_params(out / f"params_{i}.json", ctrl.name, r["params"], Ts=world.Ts, tuned_by="jaxforce tune --per-scenario membrane",
                    config=cfg.name, membrane=name, certified=rows[-1]["certified"])
    rep = {"name": cfg.name, "by": by, "rows": rows, "timing_s": time.perf_counter() - t0,
           "manifest": manifest(cfg.as_dict(), cfg.seed, fingerprint=fingerprint(cfg.as_dict()))}
    from jaxforce.io import atomic_write_text, write_json

    write_json(out / "per_scenario.json", rep)
    L = [f"# Per-membrane tuning: {cfg.name}", "", f"{len(rows)} problems tuned at once (`--per-scenario {by}`); "
         "objective as configured, exact sign; held-out: the held-out frequencies and seeds on the same membrane.",
         "", "| # | membrane | train start | train tuned | held-out start | held-out tuned | certified |",
         "|---|---|---|---|---|---|---|"]
    for i, r in enumerate(rows):
        L.append(f"| {i} | {r['membrane']} | {r['train_start']:.4g} | {r['train_tuned']:.4g} | "
                 f"{r['heldout_start']:.4g} | {r['heldout_tuned']:.4g} | {r['certified']} |")
    atomic_write_text(out / "per_scenario.md", "\n".join(L) + "\n")
    rd.mark_part("results", rd.fingerprint, ["per_scenario.json", "per_scenario.md"]
                 + [f"params_{i}.json" for i in range(len(rows))])
    return rep


# The rows of ``python -m tuning.bench`` for the tuner's two gradient modes (the reverse one runs
# through the checkpointed simulation, see make_objective above).
REVERSE_GRADIENT = reverse_mode(checkpoint=True)
FORWARD_GRADIENT = FORWARD_MODE


def tuner_gradient_method(cfg) -> str:
    """The ``tuning.bench`` row of the gradient mode the tuner uses for ``cfg`` (``optimizer.grad_mode``)."""
    n = count_scalars(build_reparam(cfg).init())
    return FORWARD_GRADIENT if uses_forward_mode(cfg.optimizer, n) else REVERSE_GRADIENT


def measured_grad_cost_ratio(path: str = "tuning/results/bench.json", method: str = REVERSE_GRADIENT) -> float | None:
    """The gradient/forward cost ratio of gradient mode ``method`` (a row name of ``python -m
    tuning.bench``) that the benchmark measured, if its JSON is there (older files: their fastest mode)."""
    try:
        with open(locate(path)) as f:
            res = json.load(f)
        rows = {r["method"]: r for r in res.get("rows", [])}
        if method in rows:
            return float(rows[method]["ratio_to_forward"])
        return float(res["best_ratio"])
    except (OSError, KeyError, TypeError, ValueError):
        return None
