"""Axis labels and display units of a sweep's plots.

Parameters take their symbol and unit from the package's one registry,
:mod:`jaxforce.units` (``membrane.lam`` -> ``λ [N/m^nu]``). This module adds
only what that registry does not hold: the sweep's derived axes, the
reference and start, and the metrics, which are shown in a display unit
(forces in mN: :func:`scale` is the factor from the code's SI value).
"""

from __future__ import annotations

from typing import NamedTuple


class Label(NamedTuple):
    """Symbol, unit as displayed, and factor from the code's value to that unit."""

    symbol: str
    unit: str
    scale: float = 1.0


_MN = 1e3  # N -> mN

SWEEP_LABELS: dict[str, Label] = {
    # derived axes (jaxforce.sweep.targets.DERIVED)
    "membrane.a_hc": Label("a_hc", "s/m"),
    "membrane.thickness": Label("thickness", "x nominal"),
    "plant.friction.level": Label("friction level", "x nominal"),
    "params.b_nominal": Label("nominal b", "N/V"),
    # reference and start
    "reference.freq": Label("f_ref", "Hz"),
    "reference.peak": Label("F_peak", "N"),
    "reference.offset": Label("F_pre", "N"),
    "x0": Label("x_0", "m"),
    # metrics (jaxforce.metrics)
    "rmse": Label("RMSE", "mN", _MN),
    "mae": Label("MAE", "mN", _MN),
    "maxae": Label("MaxAE", "mN", _MN),
    "maxae_pct": Label("MaxAE", "% of 0.2 N"),  # of the paper's peak, whatever the run's (docs/model.md 7.1)
    "maxae_t": Label("t at MaxAE", "s"),
    "max_F": Label("max F", "mN", _MN),
    "tv_u": Label("TV(u)", "V"),
    "effort_nn": Label("Σ|u_NN|", "V"),
    "effort_s": Label("Σ|u_s|", "V"),
    "nn_share": Label("RBFNN share", "-"),
    "thm1_fraction": Label("Theorem 1 fraction", "-"),
    "v_decrease_fraction": Label("V decrease fraction", "-"),
    "e_trend": Label("||e|| trend", "[e]/s"),  # slope of ||e|| = ||[e_F, int e_F]||
}


def label(name: str) -> str:
    """``"symbol [unit]"`` of a path or metric (the name itself where nothing is known)."""
    lab = SWEEP_LABELS.get(name)
    if lab is None:
        from ..units import label as unit_label

        return unit_label(name)
    return f"{lab.symbol} [{lab.unit}]" if lab.unit != "-" else lab.symbol


def unit(name: str) -> str:
    """The displayed unit of a metric (``"-"``: dimensionless, or a name without a sweep label)."""
    lab = SWEEP_LABELS.get(name)
    return lab.unit if lab else "-"


def scale(name: str) -> float:
    """Factor from the code's value of ``name`` to its displayed unit (1 for parameters)."""
    lab = SWEEP_LABELS.get(name)
    return lab.scale if lab else 1.0
