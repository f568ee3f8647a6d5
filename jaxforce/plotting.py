"""Figures for papers (matplotlib, Agg backend, no display needed): one style registry, one saver.

* :func:`style` gives every controller one colour (Okabe-Ito, colour-blind
  safe), line style and marker, the same in every figure of every command;
  :data:`SIGNALS` does the same for reference, true and measured force.
* :func:`save` writes a figure in several formats (``png``, ``pdf``,
  ``svg``) atomically, with the permissions of the umask.
* :func:`plot_tracking` and :func:`plot_control` are the figures of
  ``jaxforce simulate``: units on every axis, force errors in mN, legends
  outside the data, the divergence step marked.
"""

from __future__ import annotations

import warnings
import zlib
from pathlib import Path
from typing import Iterable, NamedTuple

import numpy as np

from .validation import ParameterError

FORMATS = ("png", "pdf", "svg")
"""Figure formats :func:`save` writes."""

OKABE_ITO = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")
"""The Okabe-Ito colour-blind-safe palette (blue, vermillion, green, purple, orange, sky, yellow, black)."""


class Style(NamedTuple):
    """How one controller or signal is drawn: ``color``, ``linestyle``, ``marker``, ``label``."""

    color: str
    linestyle: str
    marker: str
    label: str

    def kwargs(self, markevery: int | float | None = 0.1) -> dict:
        """Keyword arguments for ``Axes.plot`` (markers every ``markevery`` of the line; ``None``: no markers)."""
        kw = {"color": self.color, "linestyle": self.linestyle, "label": self.label}
        if markevery is not None and self.marker:
            kw.update(marker=self.marker, markevery=markevery, markersize=4)
        return kw


CONTROLLER_STYLES: dict[str, Style] = {
    "proposed": Style(OKABE_ITO[0], "-", "o", "proposed"),
    "wo_smc": Style(OKABE_ITO[2], "--", "s", "w/o SMC"),
    "pid_dob": Style(OKABE_ITO[1], "-.", "^", "PID+DOB"),
    "mfitsmc": Style(OKABE_ITO[3], ":", "D", "MFITSMC"),
}
"""The built-in controllers' styles (distinct in colour, line style and marker, so also in grey print)."""

_SPARE = [Style(c, ls, m, "") for c, ls, m in zip(OKABE_ITO[4:], ("-", "--", "-.", ":"), ("v", "P", "X", "*"))]

SIGNALS: dict[str, Style] = {
    "reference": Style("#000000", "--", "", "reference $F_d$"),
    "true": Style(OKABE_ITO[0], "-", "", "true force $F$"),
    "measured": Style("#7f7f7f", "-", "", "measured force $F_m$"),
}
"""Styles of the force signals in tracking plots."""

DIVERGED_COLOR = OKABE_ITO[1]


def style(controller_name: str) -> Style:
    """The style of a controller: the built-ins' fixed ones, a stable spare one for any other name."""
    s = CONTROLLER_STYLES.get(controller_name)
    if s is None:
        s = _SPARE[zlib.crc32(controller_name.encode()) % len(_SPARE)]._replace(label=controller_name)
    return s


def parse_formats(spec: str | Iterable[str]) -> tuple[str, ...]:
    """``"png,pdf"`` -> ``("png", "pdf")`` (case and a leading dot ignored, repeats dropped); an unknown
    format, an empty list or an empty item (``"png,"``) is a :class:`ParameterError`."""
    items = [s.strip().lower().lstrip(".") for s in (spec.split(",") if isinstance(spec, str) else spec)]
    if not any(items):
        raise ParameterError(f"--format = {spec!r} is empty; allowed: a comma-separated list of {list(FORMATS)}")
    if not all(items):
        raise ParameterError(f"--format = {spec!r} has an empty value; allowed: a comma-separated list of "
                             f"{list(FORMATS)}")
    bad = [s for s in items if s not in FORMATS]
    if bad:
        raise ParameterError(f"--format: {bad[0]!r} is not a figure format; allowed: {list(FORMATS)}")
    return tuple(dict.fromkeys(items))


DPI_RANGE = (20, 1200)
"""The figure resolutions every command accepts, dots per inch."""


def check_dpi(dpi, where: str = "figure") -> None:
    """Raise :class:`ParameterError` unless ``dpi`` is an integer in :data:`DPI_RANGE`."""
    from .validation import check_int

    check_int(where, "dpi", dpi, *DPI_RANGE)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path_stem: str | Path, formats: Iterable[str] = ("png",), dpi: int = 150) -> list[Path]:
    """Write ``fig`` as ``path_stem.<format>`` for each format, atomically; closes the figure.

    Args:
      fig: a matplotlib figure.
      path_stem: the file name without suffix (a suffix given is replaced).
      formats: any of :data:`FORMATS`.
      dpi: resolution of raster formats.

    Returns:
      The files written, in the order of ``formats``.
    """
    from .io import atomic_write

    formats = parse_formats(formats)
    stem = Path(path_stem)
    stem = stem.with_suffix("") if stem.suffix.lstrip(".") in FORMATS else stem
    out = []
    try:
        for fmt in formats:
            path = stem.with_name(f"{stem.name}.{fmt}")
            with warnings.catch_warnings():  # constrained layout's "collapsed" notice on tiny runs: layout still fine
                warnings.filterwarnings("ignore", message="constrained_layout not applied")
                atomic_write(path, lambda f, fmt=fmt: fig.savefig(f, format=fmt, dpi=dpi), binary=True)
            out.append(path)
    finally:
        _plt().close(fig)
    return out


def legend_above(ax, ncol: int = 3) -> None:
    """A legend in one row above the axes, off the data."""
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01, 1.0, 0.1), mode="expand", ncol=ncol, fontsize=8,
              frameon=False, borderaxespad=0.0, handlelength=2.5)


def mark_divergence(axes, t: float | None, why: str = "") -> None:
    """A vertical line and a note at the divergence time ``t`` (s) on every axis; nothing when ``t`` is None."""
    if t is None:
        return
    for i, ax in enumerate(axes):
        lo, hi = ax.get_xlim()
        ax.axvline(t, color=DIVERGED_COLOR, lw=1.2, ls="-", zorder=5)
        ax.axvspan(t, hi, color=DIVERGED_COLOR, alpha=0.08, zorder=0)
        if i == 0:  # on the side of the line with more room, so it stays inside the axes (off the y label)
            right = t < 0.5 * (lo + hi)
            ax.annotate(f"DIVERGED at t = {t:.3f} s" + (f"\n({why})" if why else ""), xy=(t, 0.5),
                        xycoords=("data", "axes fraction"), xytext=(4 if right else -4, 0),
                        textcoords="offset points", ha="left" if right else "right", va="center", fontsize=8,
                        color=DIVERGED_COLOR, bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})


def _cut(t: np.ndarray, diverged_at: float | None, *arrays):
    """The samples before the divergence (after it the plant is frozen: not a trajectory)."""
    keep = t <= diverged_at if diverged_at is not None else np.ones_like(t, dtype=bool)
    return (t[keep],) + tuple(np.asarray(a)[keep] for a in arrays)


def plot_tracking(traj, path_stem: str | Path, title: str = "", formats: Iterable[str] = ("png",), dpi: int = 150,
                  diverged_at: float | None = None, diverged_why: str = "") -> list[Path]:
    """Force tracking and error (like the paper's Fig. 6): ``F_d``, true and measured ``F`` in N; error in mN.

    The measured force is drawn on top, thin and translucent, so neither it
    nor the true force hides the other.

    Args:
      traj: a single-run :class:`~jaxforce.Trajectory`.
      path_stem: file name without suffix.
      title: figure title.
      formats, dpi: see :func:`save`.
      diverged_at: divergence time, s (marked; samples after it are not drawn).
      diverged_why: the reason, for the note.
    """
    plt = _plt()
    t, Fd, F, Fm = _cut(np.asarray(traj.t), diverged_at, traj.F_d, traj.F, traj.F_meas)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.0, 5.0), sharex=True, gridspec_kw={"height_ratios": [2, 1]},
                                 layout="constrained")
    a1.plot(t, F, lw=1.4, zorder=2, **SIGNALS["true"].kwargs(None))
    a1.plot(t, Fd, lw=1.2, zorder=3, **SIGNALS["reference"].kwargs(None))
    a1.plot(t, Fm, lw=0.5, alpha=0.6, zorder=4, **SIGNALS["measured"].kwargs(None))
    a1.set_ylabel("force [N]")
    legend_above(a1)
    a1.grid(alpha=0.3)
    a2.plot(t, 1e3 * (Fd - F), color=OKABE_ITO[1], lw=0.9, label="$F_d - F$")
    a2.axhline(0.0, color="0.5", lw=0.5)
    a2.set_ylabel("force error $F_d - F$ [mN]")
    a2.set_xlabel("time $t$ [s]")
    a2.grid(alpha=0.3)
    a2.set_xlim(float(np.asarray(traj.t)[0]), float(np.asarray(traj.t)[-1]))
    mark_divergence((a1, a2), diverged_at, diverged_why)
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path_stem, formats, dpi)


def plot_control(traj, path_stem: str | Path, title: str = "", formats: Iterable[str] = ("png",), dpi: int = 150,
                 diverged_at: float | None = None, diverged_why: str = "") -> list[Path]:
    """The control signal and its parts, in V: ``u`` and ``u_F``; ``u_NN`` and ``u_s``; the adaptive gain.

    ``u_s`` has a panel of its own with ``u_NN`` (both are small next to
    ``u_F``), so it is never buried under the feedback part.
    """
    plt = _plt()
    t, u, uF, uNN, us, rho, ustar = _cut(np.asarray(traj.t), diverged_at, traj.u, traj.u_F, traj.u_NN, traj.u_s,
                                         traj.rho_hat, traj.u_n_star)
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7.0, 6.0), sharex=True, layout="constrained")
    a1.plot(t, u, color=OKABE_ITO[0], lw=1.0, label="$u$ (total)")
    a1.plot(t, uF, color=OKABE_ITO[4], lw=0.9, ls="--", label="$u_F$ (feedforward-feedback)")
    a1.set_ylabel("control signal $u$ [V]")
    legend_above(a1, ncol=2)
    a2.plot(t, uNN, color=OKABE_ITO[2], lw=0.9, label="$u_{NN}$ (RBFNN)")
    a2.plot(t, us, color=OKABE_ITO[3], lw=0.7, ls="-", alpha=0.9, label="$u_s$ (SMC)")
    a2.set_ylabel("$u_{NN}$, $u_s$ [V]")
    legend_above(a2, ncol=2)
    a3.plot(t, rho, color=OKABE_ITO[3], lw=1.0, label=r"$\hat\rho$ (adaptive SMC gain)")
    a3.plot(t, np.abs(ustar - uNN), color="#7f7f7f", lw=0.5, alpha=0.6, label=r"$|u_n^* - u_{NN}|$")
    a3.set_ylabel(r"$\hat\rho$, $|\varepsilon|$ [V]")
    a3.set_xlabel("time $t$ [s]")
    legend_above(a3, ncol=2)
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
    a3.set_xlim(float(np.asarray(traj.t)[0]), float(np.asarray(traj.t)[-1]))
    mark_divergence((a1, a2, a3), diverged_at, diverged_why)
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path_stem, formats, dpi)
