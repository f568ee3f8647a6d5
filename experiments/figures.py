"""Figures like the paper's Figs. 6-13 (matplotlib, Agg backend), in PNG, PDF and/or SVG.

``data[condition][controller][freq]`` is a :class:`experiments.simulations.RunSet`
recorded with trajectories; curves show seed 0, boxplots pool every seed.
Force errors are drawn in mN; every controller has its own colour (Okabe-Ito,
colour-blind safe), line style and marker (:func:`jaxforce.plotting.style`); legends sit above
the axes, off the data.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jaxforce import plotting  # noqa: E402

from . import paper  # noqa: E402

REFERENCE = {"color": "#000000", "linestyle": "--"}
MN = 1e3  # N -> mN
N_MARKERS = 12  # markers per curve


def style(name: str) -> dict:
    """Colour, line style and marker of controller ``name``: the package's one palette (:func:`jaxforce.plotting.style`)."""
    st = plotting.style(name)
    return {"color": st.color, "linestyle": st.linestyle, "marker": st.marker or None}


def _save(fig, path: Path, dpi: int, formats) -> list[Path]:
    out = []
    for fmt in formats:
        p = Path(f"{path}.{fmt}")  # not with_suffix: "0.2Hz" would lose its ".2Hz"
        fig.savefig(p, dpi=dpi, bbox_inches="tight")
        out.append(p)
    plt.close(fig)
    return out


def _legend_above(fig, ax, ncol: int) -> None:
    """The legend of ``ax``'s lines above the figure's axes (never over the data)."""
    h, lab = ax.get_legend_handles_labels()
    fig.legend(h, lab, loc="outside upper center", ncol=ncol, fontsize=8, frameon=False)


def tracking(rs, title: str, path: Path, dpi: int, formats, name: str = "proposed") -> list[Path]:
    """Reference and true force (top), error in mN (bottom): paper Figs. 6-8 and 11-13."""
    fig, (a, b) = plt.subplots(2, 1, figsize=(6.4, 4.6), sharex=True, layout="constrained")
    st = style(name)
    a.plot(rs.t, rs.F_d, lw=1.6, label="reference $F_d$", **REFERENCE, zorder=3)
    a.plot(rs.t, rs.F[0], color=st["color"], lw=1.0, alpha=0.9, label="true force $F$", zorder=2)
    a.set_ylabel("force [N]")
    a.set_title(title, fontsize=10)
    b.plot(rs.t, MN * rs.error[0], color=st["color"], lw=0.7)
    b.set_ylabel("error $F_d - F$ [mN]")
    b.set_xlabel("time [s]")
    for ax in (a, b):
        ax.grid(alpha=0.3)
    _legend_above(fig, a, 2)
    return _save(fig, path, dpi, formats)


def boxplots(runs: dict, controllers, title: str, path: Path, dpi: int, formats, stride: int = 5) -> list[Path]:
    """Force-error boxplots (mN) per controller and frequency (paper Fig. 9), all seeds pooled."""
    fig, axes = plt.subplots(1, len(paper.FREQS), figsize=(9.0, 3.6), layout="constrained")
    for ax, f in zip(axes, paper.FREQS):
        errs = [MN * runs[n][f].error[:, ::stride].ravel() for n in controllers]
        bp = ax.boxplot(errs, showfliers=True, widths=0.6, patch_artist=True,
                        flierprops={"markersize": 1.5, "alpha": 0.3}, medianprops={"color": "black"})
        for patch, flier, n in zip(bp["boxes"], bp["fliers"], controllers):
            st = style(n)
            patch.set(facecolor=st["color"], alpha=0.35, edgecolor=st["color"])
            flier.set(marker=st["marker"] or "o", markeredgecolor=st["color"])
        ax.set_xticks(range(1, len(controllers) + 1), [paper.LABELS.get(n, n) for n in controllers], rotation=30,
                      fontsize=8)
        ax.set_title(f"{f:g} Hz", fontsize=10)
        ax.grid(alpha=0.3, axis="y")
        ax.set_xlabel("controller")
    axes[0].set_ylabel("force error $F_d - F$ [mN]")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path, dpi, formats)


def _marks(n: int, i: int, k: int) -> tuple[int, int]:
    """``markevery`` for curve ``i`` of ``k``: markers staggered so that curves' markers do not coincide."""
    step = max(1, n // N_MARKERS)
    return (i * step // k, step)


def draw_order(runs: dict) -> list[str]:
    """Controllers ordered largest RMS error (seed 0) first: drawn in this order, the smallest lie on top."""
    return sorted(runs, key=lambda n: -float(np.sqrt(np.mean(runs[n].error[0] ** 2))))


def error_curves(runs: dict, controllers, title: str, path: Path, dpi: int, formats) -> list[Path]:
    """Force errors (mN) of all controllers per frequency (paper Fig. 10).

    Curves are drawn largest RMS error first, so the smallest errors lie on top
    and no controller's curve is buried under a larger one's.
    """
    fig, axes = plt.subplots(len(paper.FREQS), 1, figsize=(6.4, 7.0), sharex=False, layout="constrained")
    for ax, f in zip(axes, paper.FREQS):
        for z, n in enumerate(draw_order({n: runs[n][f] for n in controllers})):
            rs, st = runs[n][f], style(n)
            ax.plot(rs.t, MN * rs.error[0], color=st["color"], linestyle=st["linestyle"], marker=st["marker"],
                    markevery=_marks(len(rs.t), controllers.index(n), len(controllers)), markersize=4, lw=0.9, alpha=0.9, zorder=2 + z,
                    label=paper.LABELS.get(n, n))
        ax.set_title(f"{f:g} Hz", fontsize=9)
        ax.set_ylabel("error [mN]")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    # one legend for all panels, in the controllers' own order
    h, lab = axes[0].get_legend_handles_labels()
    by = dict(zip(lab, h))
    names = [paper.LABELS.get(n, n) for n in controllers]
    fig.legend([by[x] for x in names], names, loc="outside lower center", ncol=len(names), fontsize=8,
               frameon=False)  # below the axes: the title is above
    fig.suptitle(title, fontsize=10)
    return _save(fig, path, dpi, formats)


def rmse_bars(data: dict, controllers, path: Path, dpi: int, formats) -> list[Path]:
    """RMSE (mN) mean +- std per controller, frequency and condition (robustness overview)."""
    conds = list(data)
    fig, axes = plt.subplots(1, len(conds), figsize=(3.2 * len(conds), 3.4), layout="constrained")
    axes = np.atleast_1d(axes)
    w = 0.8 / len(controllers)
    hatches = {"-": "", "--": "//", "-.": "..", ":": "xx"}
    for ax, c in zip(axes, conds):
        for i, n in enumerate(controllers):
            m = [MN * np.mean(data[c][n][f].metrics["rmse"]) for f in paper.FREQS]
            s = [MN * np.std(data[c][n][f].metrics["rmse"]) for f in paper.FREQS]
            x = np.arange(len(paper.FREQS)) + (i - (len(controllers) - 1) / 2) * w
            st = style(n)
            ax.bar(x, m, w, yerr=s, color=st["color"], hatch=hatches.get(st["linestyle"], ""), edgecolor="white",
                   label=paper.LABELS.get(n, n))
        ax.set_xticks(range(len(paper.FREQS)), [f"{f:g} Hz" for f in paper.FREQS])
        ax.set_xlabel("reference frequency [Hz]")
        ax.set_title(c.replace("_", " "), fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_ylabel("RMSE [mN]")
    _legend_above(fig, axes[0], len(controllers))
    return _save(fig, path, dpi, formats)


def make_all(data: dict, controllers, fig_dir: Path, dpi: int = 100, formats=("png",)) -> list[Path]:
    """Write every figure into ``fig_dir`` in every format; returns their paths."""
    fig_dir = Path(fig_dir)
    out: list[Path] = []
    single, two, harsh = data["single_layer"], data["two_layer"], data["harsh"]
    if "proposed" in controllers:
        for f in paper.FREQS:
            out += tracking(single["proposed"][f], f"proposed, single-layer membrane, {f:g} Hz (cf. Figs. 6-8)",
                            fig_dir / f"tracking_proposed_{f:g}Hz", dpi, formats)
        for f in paper.FREQS:
            out += tracking(two["proposed"][f], f"proposed, two-layer membrane, {f:g} Hz (cf. Figs. 11-13)",
                            fig_dir / f"tracking_two_layer_{f:g}Hz", dpi, formats)
    out += boxplots(single, controllers, "force error, single-layer membrane (cf. Fig. 9)",
                    fig_dir / "boxplot_errors", dpi, formats)
    out += error_curves(single, controllers, "force errors, single-layer membrane (cf. Fig. 10)",
                        fig_dir / "errors_all", dpi, formats)
    out += error_curves(two, controllers, "force errors, two-layer membrane", fig_dir / "errors_two_layer", dpi,
                        formats)
    out += error_curves(harsh, controllers, "force errors, harsh world", fig_dir / "errors_harsh", dpi, formats)
    out += rmse_bars(data, controllers, fig_dir / "rmse_conditions", dpi, formats)
    return out
