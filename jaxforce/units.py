"""The one registry of parameter quantities: unit, symbol, paper equation and shape, by dotted path.

Keys are the dotted paths of :func:`jaxforce._pytree.to_dict` (``gains.alpha``,
``rbf.centres``, ``membrane.lam``), grouped by the class that owns the tree
(a controller's params class, or ``World``). Units are plain ASCII (they go
into C comments and CSV headers; ``nu`` is the Hunt-Crossley exponent, ``[s]``
the unit of the sliding variable ``s = e^T P B``); symbols are Unicode (for
figure labels). They restate the unit comment beside each dataclass field
(``mu: Array = 10.0  # -``); ``tests/test_units.py`` checks that the two agree
and that every leaf of every built-in controller has an entry.

Shapes use names for sizes that may vary (``"n"``: the number of RBF
centres); a name must take the same value everywhere in one tree.

Used by :mod:`jaxforce.io` (units in parameter files), :mod:`jaxforce.export`
(C header comments) and figure labels (:func:`label`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ._pytree import to_dict
from .validation import ParameterError


class Quantity(NamedTuple):
    """One parameter: ``unit`` (ASCII, ``-`` for dimensionless), ``symbol``, ``eq`` (paper), ``shape``."""

    unit: str
    symbol: str
    eq: str = ""
    shape: tuple = ()


Q = Quantity
_FILTERS = {
    "filters.fc_F": Q("Hz", "f_c,F", "front-end"),
    "filters.fc_x": Q("Hz", "f_c,x", "front-end"),
}

PARAMS: dict[str, dict[str, Quantity]] = {
    "LearningParams": {
        "b_hat": Q("N/V", "b̂", "eq. 13"),
        "gains.mu": Q("-", "μ", "eq. 13"),
        "gains.alpha": Q("s", "α", "eq. 13"),
        "gains.beta": Q("1/s", "β", "eq. 13"),
        **_FILTERS,
        "rbf.centres": Q("-", "μ_i", "eq. 17", ("n", 3)),
        "rbf.widths": Q("-", "σ_i", "eq. 17", ("n",)),
        "rbf.scale": Q("m, m/s, N/s", "χ scale", "eq. 17", (3,)),
        "rbf.kappa": Q("V/(s [s])", "κ", "eq. 24"),
        "rbf.w_max": Q("V", "w_max", "eq. 24"),
        "smc.rho": Q("V/(s [s])", "ρ", "eq. 28"),
        "smc.rho0": Q("V", "ρ̂(0)", "eq. 28"),
        "smc.theta": Q("V", "Θ_ρ", "eq. 29"),
        "smc.v_proj": Q("V", "v", "eq. 29"),
        "smc.boundary": Q("[s]", "boundary layer", "eq. 25"),
        "q": Q("-", "Q", "eq. 23", (2,)),
    },
    "PIDDOBParams": {
        "kp": Q("V/N", "k_p", "baseline i"),
        "ki": Q("V/(N s)", "k_i", "baseline i"),
        "kd": Q("V s/N", "k_d", "baseline i"),
        "m_n": Q("kg", "m_n", "baseline i"),
        "c_n": Q("N s/m", "c_n", "baseline i"),
        "b_n": Q("N/V", "b_n", "baseline i"),
        "f_q": Q("Hz", "f_Q", "baseline i"),
        "zeta_q": Q("-", "ζ_Q", "baseline i"),
        **_FILTERS,
    },
    "MFITSMCParams": {
        "g_bar": Q("N/(s V)", "ḡ", "baseline ii"),
        "g_max": Q("N/(s V)", "g_max", "baseline ii"),
        "k1": Q("1/s", "k_1", "baseline ii"),
        "k2": Q("N^(1-gamma_e)/s", "k_2", "baseline ii"),
        "gamma_e": Q("-", "γ_e", "baseline ii"),
        "K1": Q("1/s", "K_1", "baseline ii"),
        "K2": Q("N^(1-gamma_s)/s", "K_2", "baseline ii"),
        "gamma_s": Q("-", "γ_s", "baseline ii"),
        "u_max": Q("V", "u_max", "baseline ii"),
        **_FILTERS,
    },
    "World": {
        "plant.m": Q("kg", "m", "eq. 1"),
        "plant.c": Q("N s/m", "c", "eq. 1"),
        "plant.k": Q("N/m", "k", "eq. 1"),
        "plant.b": Q("N/V", "b", "eq. 1"),
        "plant.travel": Q("m", "x range", "", (2,)),
        "plant.drive.u_max": Q("V", "u_max", "eq. 1"),
        "plant.drive.u_dz": Q("V", "u_dz", "eq. 1"),
        "plant.drive.dac_step": Q("V", "DAC step", ""),
        "plant.friction.F_c": Q("N", "F_c", "eq. 1"),
        "plant.friction.F_s": Q("N", "F_s", "eq. 1"),
        "plant.friction.v_s": Q("m/s", "v_s", "eq. 1"),
        "plant.friction.v_eps": Q("m/s", "v_ε", "eq. 1"),
        "plant.friction.sigma0": Q("N/m", "σ_0", "eq. 1"),
        "plant.friction.sigma1": Q("N s/m", "σ_1", "eq. 1"),
        "plant.friction.sigma2": Q("N s/m", "σ_2", "eq. 1"),
        "plant.hysteresis.A": Q("-", "A", "eq. 1"),
        "plant.hysteresis.beta": Q("1/m", "β_BW", "eq. 1"),
        "plant.hysteresis.gamma": Q("1/m", "γ_BW", "eq. 1"),
        "plant.hysteresis.k_h": Q("N/m", "k_h", "eq. 1"),
        "membrane.lam": Q("N/m^nu", "λ", "eq. 2"),
        "membrane.gamma": Q("N s/m^(nu+1)", "γ", "eq. 2"),
        "membrane.nu": Q("-", "ν", "eq. 2"),
        "sensors.force_noise": Q("N", "σ_F", ""),
        "sensors.encoder_res": Q("m", "encoder step", ""),
        "sensors.amp_cutoff": Q("Hz", "f_amp", ""),
        "Ts": Q("s", "T_s", ""),
        "substeps": Q("-", "RK4 substeps", ""),
        "delay": Q("samples", "delay", ""),
    },
}
"""Quantities by owning class name, then dotted path."""


MISLABELLED = {("MFITSMCParams", "K2"): "(N s)^(1-gamma_s)/s"}
"""Unit labels that earlier versions wrote into parameter files by mistake, by ``(params class, path)``:
the values were always in today's unit (MFITSMC's surface ``s`` is in N, so ``K2`` is in
``N^(1-gamma_s)/s``), so a file that carries the old label reads as it is."""


def same_unit(owner: Any, path: str, written: str) -> bool:
    """Whether the unit ``written`` in a parameter file for ``path`` is jaxforce's (or its old mislabel)."""
    want = unit(owner, path)
    return not want or written == want or MISLABELLED.get((type(owner).__name__, path)) == written


def quantity(owner: str | type | Any, path: str) -> Quantity | None:
    """The :class:`Quantity` of ``path`` in a tree of class ``owner`` (a name, a class or an instance), or ``None``."""
    name = owner if isinstance(owner, str) else (owner.__name__ if isinstance(owner, type) else type(owner).__name__)
    q = PARAMS.get(name, {}).get(path)
    if q is None and name != "World":  # a params class of a user's controller: nothing known
        return None
    return q


def unit(owner: Any, path: str) -> str:
    """The unit of ``path`` (``""`` when the registry does not know it)."""
    q = quantity(owner, path)
    return q.unit if q else ""


def label(path: str, owner: Any = "World") -> str:
    """An axis label such as ``λ [N/m^nu]``; a path the registry does not know is returned as it is.

    ``path`` may carry the sweep's prefixes ``world.`` or ``params.``.
    """
    for prefix in ("world.", "params."):
        if path.startswith(prefix):
            path = path[len(prefix):]
    q = quantity(owner, path)
    if q is None and owner == "World":
        q = next((t[path] for t in PARAMS.values() if path in t), None)
    if q is None:
        return path
    return f"{q.symbol} [{q.unit}]" if q.unit != "-" else q.symbol


def leaves(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted path -> value of every numeric leaf of a parameter tree (strings and bools left out)."""
    out: dict[str, Any] = {}

    def walk(d, pre):
        for k, v in d.items():
            p = f"{pre}.{k}" if pre else k
            if isinstance(v, dict):
                walk(v, p)
            elif not isinstance(v, (str, bool)) and v is not None:
                out[p] = v

    walk(to_dict(tree), prefix)
    return out


def units_of(tree: Any) -> dict[str, str]:
    """Dotted path -> unit of every numeric leaf of ``tree`` (``""`` where unknown)."""
    return {p: unit(tree, p) for p in leaves(tree)}


def check_shapes(tree: Any, where: str = "") -> None:
    """Raise :class:`ParameterError` when an array leaf of ``tree`` has another shape than the registry's.

    Named sizes (``"n"``) must agree across the tree: ``rbf.centres`` of shape
    ``(27, 3)`` and ``rbf.widths`` of shape ``(26,)`` are refused.
    """
    owner = type(tree).__name__
    sizes: dict[str, tuple[int, str]] = {}
    for path, value in leaves(tree).items():
        q = quantity(owner, path)
        if q is None:
            continue
        got = np.shape(value)
        name = f"{where}.{path}" if where else path
        if len(got) != len(q.shape):
            raise ParameterError(f"{name} has shape {got}; expected {_fmt(q.shape, sizes)}")
        for dim, want in zip(got, q.shape):
            if isinstance(want, str):
                if want in sizes and sizes[want][0] != dim:
                    n, first = sizes[want]
                    raise ParameterError(f"{name} has shape {got}; expected {_fmt(q.shape, sizes)} "
                                         f"({want} = {n} from {first})")
                sizes.setdefault(want, (dim, path))
            elif dim != want:
                raise ParameterError(f"{name} has shape {got}; expected {_fmt(q.shape, sizes)}")


def _fmt(shape: tuple, sizes: dict) -> str:
    dims = [str(sizes[d][0]) if isinstance(d, str) and d in sizes else str(d) for d in shape]
    return "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"
