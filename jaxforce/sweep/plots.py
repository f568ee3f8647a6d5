"""Plots of a sweep: a heatmap over two axes, or lines over one.

* Axis labels and units come from :mod:`jaxforce.sweep.labels` (``λ [N/m^ν]``);
  the metric is shown in its display unit (MaxAE in mN) on the colour bar or
  the y axis.
* The pass threshold is drawn: a contour on heatmaps, a dashed line on line plots.
* Runs that are not ok are overlaid by class (:data:`MARKERS`): on a heatmap a
  cell where most runs are not ok carries the marker of its most common class;
  cells without any run that has metrics (all diverged) are grey, not blank.
* Grid axes are drawn cell by cell on an even index scale labelled with their
  values, so no cell vanishes whatever the spacing of a value list; sampled
  axes are binned on their value scale (log where the range is log).
* Colour-blind-safe: ``cividis`` for heatmaps, the Okabe-Ito palette with a
  distinct line style and marker per controller for lines.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from . import labels
from .table import controllers_of, rows_of

#: Okabe & Ito (2008) colour-blind-safe palette (black first for the first controller).
PALETTE = ("#000000", "#E69F00", "#56B4E9", "#009E73", "#D55E00", "#0072B2", "#CC79A7", "#F0E442")
LINESTYLES = ("-", "--", "-.", ":")
LINE_MARKERS = ("o", "s", "^", "D", "v", "P")
#: Overlay marker per status class (``status`` column); other classes get ``"*"``.
MARKERS = {"diverged": "X", "limit_cycle": "o", "contact_lost": "v", "saturated": "s", "large_error": "d"}
_GRID_MAX = 64  # at most this many distinct values: drawn cell by cell
_OVERLAY = "#D55E00"  # Okabe-Ito vermillion: not-ok markers
_NO_DATA = "#bbbbbb"
_XTICKS, _YTICKS = 5, 8  # at most this many tick intervals on a heatmap's x and y axes


def _halo():
    import matplotlib.patheffects as pe

    return pe.withStroke(linewidth=3.2, foreground="white")


def _marker(cls: str) -> str:
    return MARKERS.get(cls, "*")


def _threshold_label(metric: str, value: float) -> str:
    """``"pass threshold (20 mN)"``: the threshold in the metric's display unit."""
    lab = labels.SWEEP_LABELS.get(metric)
    return f"pass threshold ({value:g}{f' {lab.unit}' if lab and lab.unit != '-' else ''})"


def _axis_cells(v: np.ndarray, log: bool, bins: int, nticks: int = _YTICKS, sampled: bool = False):
    """``(edges, index of each value, tick positions, tick labels, scale)`` of one axis (at most ``nticks`` + 1
    ticks): cell by cell for a grid axis of at most :data:`_GRID_MAX` values, else (and always for a
    ``sampled`` axis, whose every point has its own value) ``bins`` bins on the value scale."""
    from matplotlib.ticker import MaxNLocator

    u = np.unique(v)
    if len(u) <= _GRID_MAX and not sampled:
        ticks = MaxNLocator(nticks, integer=True).tick_values(0, len(u) - 1).astype(int)
        ticks = ticks[(ticks >= 0) & (ticks < len(u))]
        return np.arange(len(u) + 1) - 0.5, np.searchsorted(u, v), ticks, [f"{x:.3g}" for x in u[ticks]], "linear"
    f, g = (np.log, np.exp) if log else ((lambda a: a), (lambda a: a))
    e = np.linspace(f(u[0]), f(u[-1]), bins + 1)
    return g(e), np.clip(np.searchsorted(e, f(v), side="right") - 1, 0, bins - 1), None, None, "log" if log else "linear"


def _cells(xi, yi, shape, z, stopped, status):
    """Per cell: mean of ``z`` over runs with metrics, and the dominant non-ok class where most runs are not ok."""
    s, n, tot = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    np.add.at(tot, (xi, yi), 1)
    m = ~stopped & np.isfinite(z)
    np.add.at(s, (xi[m], yi[m]), z[m])
    np.add.at(n, (xi[m], yi[m]), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, s / np.where(n > 0, n, 1), np.nan)
    overlay = {}
    bad = status != "ok"
    for i, j in set(zip(xi[bad].tolist(), yi[bad].tolist())):
        here = (xi == i) & (yi == j)
        if bad[here].sum() * 2 > here.sum():
            classes, counts = np.unique(status[here & bad], return_counts=True)
            overlay[(i, j)] = str(classes[np.argmax(counts)])
    return mean, overlay


def _save(fig, path_stem: Path, formats: Sequence[str], dpi: int) -> list[Path]:
    out = []
    for fmt in formats:
        p = path_stem.with_suffix("." + fmt)
        fig.savefig(p, dpi=dpi, bbox_inches="tight")
        out.append(p)
    return out


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_heatmap(table: dict[str, np.ndarray], metric: str, x: str, y: str, path_stem: str | os.PathLike, *,
                 log: tuple[bool, bool] = (False, False), threshold: float | None = None,
                 formats: Sequence[str] = ("png",), dpi: int = 150, bins: int = 24,
                 sampled: tuple[bool, bool] = (False, False)) -> list[Path]:
    """Heatmap of ``metric`` over ``x`` and ``y``, one panel per controller, shared colour scale.

    A cell is the mean over its runs with metrics (other axes and seeds
    averaged); ``sampled`` axes (random / LHS) are binned into ``bins`` bins.
    Returns the files written (``path_stem`` + ``.png``, ...).
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

    from .status import is_diverged

    plt = _pyplot()
    ctrls = controllers_of(table)
    sc = labels.scale(metric)
    xa = _axis_cells(table[x], log[0], bins, _XTICKS, sampled[0])
    ya = _axis_cells(table[y], log[1], bins, _YTICKS, sampled[1])
    shape = (len(xa[0]) - 1, len(ya[0]) - 1)
    panels = []
    for c in ctrls:
        r = rows_of(table, c)
        xi, yi = xa[1][table["controller"] == c], ya[1][table["controller"] == c]
        panels.append(_cells(xi, yi, shape, sc * np.asarray(r[metric], float), is_diverged(r["status_code"]),
                             r["status"]))
    finite = np.concatenate([z[np.isfinite(z)] for z, _ in panels] + [np.array([])])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    cmap = plt.get_cmap("cividis").with_extremes(bad=_NO_DATA)
    fig, axs = plt.subplots(1, len(ctrls), figsize=(4.2 * len(ctrls) + 1.2, 4.4), squeeze=False, sharey=True,
                            layout="constrained")
    im, seen = None, {}
    xc, yc = 0.5 * (xa[0][1:] + xa[0][:-1]), 0.5 * (ya[0][1:] + ya[0][:-1])
    for ax, c, (z, overlay) in zip(axs[0], ctrls, panels):
        im = ax.pcolormesh(xa[0], ya[0], np.ma.masked_invalid(z.T), vmin=vmin, vmax=vmax, cmap=cmap, shading="flat")
        if threshold is not None and vmin < sc * threshold < vmax and min(shape) >= 2 and np.isfinite(z).sum() >= 4:
            # Over cells with metrics only: no contour closes around a lone cell (it would look like a marker).
            cs = ax.contour(xc, yc, np.ma.masked_invalid(z.T), levels=[sc * threshold], colors="black",
                            linewidths=1.6, path_effects=[_halo()])
            if any(len(p.vertices) for p in cs.get_paths()):
                seen.setdefault(_threshold_label(metric, sc * threshold), plt.Line2D([], [], color="black", lw=1.6))
        for (i, j), cls in overlay.items():
            ax.plot(xc[i], yc[j], _marker(cls), ms=6, mfc="white", mec=_OVERLAY, mew=1.3)
            seen.setdefault(cls, plt.Line2D([], [], ls="", marker=_marker(cls), mfc="white", mec=_OVERLAY))
        if np.isnan(z).any():
            seen.setdefault("no run with metrics", plt.Rectangle((0, 0), 1, 1, fc=_NO_DATA))
        ax.set_xscale(xa[4])
        ax.set_yscale(ya[4])
        for a, axis, n in ((xa, ax.xaxis, _XTICKS), (ya, ax.yaxis, _YTICKS)):
            if a[2] is not None:  # value labels, rotated on x: "8.07e+04" is wide
                axis.set_ticks(a[2], a[3], **(dict(rotation=30, ha="right", rotation_mode="anchor")
                                             if axis is ax.xaxis else {}))
            elif a[4] == "linear":
                axis.set_major_locator(MaxNLocator(n))
            else:  # log: 1, 2, 5 per decade labelled as the grid axes are, unlabelled minor ticks
                axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
                axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
                axis.set_minor_formatter(NullFormatter())
        ax.set_title(c)
        ax.set_xlabel(labels.label(x))
    axs[0][0].set_ylabel(labels.label(y))
    fig.colorbar(im, ax=axs[0].tolist(), label=labels.label(metric))
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=min(5, len(seen)), fontsize=8,
                   frameon=False)  # below the x labels, however tall they are
    files = _save(fig, Path(path_stem), formats, dpi)
    plt.close(fig)
    return files


def plot_lines(table: dict[str, np.ndarray], metric: str, x: str, path_stem: str | os.PathLike, *,
               log: bool = False, threshold: float | None = None, formats: Sequence[str] = ("png",),
               dpi: int = 150) -> list[Path]:
    """``metric`` over one axis, one line per controller (mean over other columns and seeds), non-ok runs marked."""
    from matplotlib.ticker import MaxNLocator

    from .status import is_diverged

    plt = _pyplot()
    sc = labels.scale(metric)
    fig, ax = plt.subplots(figsize=(6.0, 3.8))
    seen = {}
    for k, c in enumerate(controllers_of(table)):
        r = rows_of(table, c)
        xv, z = np.asarray(r[x], float), sc * np.asarray(r[metric], float)
        keep = ~is_diverged(r["status_code"]) & np.isfinite(z)
        u = np.unique(xv)
        if len(u) > _GRID_MAX:  # a sampled axis: points, and the mean per bin
            ax.plot(xv[keep], z[keep], LINE_MARKERS[k % len(LINE_MARKERS)], ms=2.5, alpha=0.35,
                    color=PALETTE[k % len(PALETTE)])
            f, g = (np.log, np.exp) if log else ((lambda a: a), (lambda a: a))
            e = np.linspace(f(u[0]), f(u[-1]), 25)
            idx = np.clip(np.searchsorted(e, f(xv), side="right") - 1, 0, 23)
            u = g(0.5 * (e[1:] + e[:-1]))
        else:
            idx = np.searchsorted(u, xv)
        mean = np.array([np.mean(z[(idx == i) & keep]) if np.any((idx == i) & keep) else np.nan for i in range(len(u))])
        ax.plot(u, mean, LINESTYLES[k % len(LINESTYLES)], marker=LINE_MARKERS[k % len(LINE_MARKERS)], ms=4,
                color=PALETTE[k % len(PALETTE)], label=c)
        for cls in sorted(set(r["status"].tolist()) - {"ok"}):
            m = r["status"] == cls
            yv = np.where(np.isfinite(z[m]), z[m], np.nanmax(np.append(z[keep], 0.0)))
            ax.plot(xv[m], yv, _marker(cls), ms=6, mfc="white", mec=_OVERLAY, ls="")
            seen.setdefault(cls, plt.Line2D([], [], ls="", marker=_marker(cls), mfc="white", mec=_OVERLAY))
    if threshold is not None:
        ax.axhline(sc * threshold, color="#555555", ls="--", lw=1.0, label=_threshold_label(metric, sc * threshold))
    if log:
        ax.set_xscale("log")
    else:  # fewer ticks than AutoLocator's: "0.00025" labels would touch
        ax.xaxis.set_major_locator(MaxNLocator(_XTICKS))
    ax.set_xlabel(labels.label(x))
    ax.set_ylabel(labels.label(metric))
    handles, names = ax.get_legend_handles_labels()
    ax.legend(handles + list(seen.values()), names + [f"{k} (not ok)" for k in seen], fontsize=8, frameon=False,
              loc="upper left", bbox_to_anchor=(1.01, 1.0))
    files = _save(fig, Path(path_stem), formats, dpi)
    plt.close(fig)
    return files


def plot_axes(p) -> tuple[str, ...]:
    """The axes the sweep's plot shows: the config's heatmap axes, else the first two (or the only one)."""
    if p.config.heatmap is not None:
        return tuple(p.config.heatmap)
    return tuple(p.design.names[:2])


def plot_sweep(table: dict[str, np.ndarray], p, out: Path) -> list[Path]:
    """The plot of a sweep into ``out``: ``heatmap_<metric>.*`` over two axes or ``lines_<metric>.*`` over one."""
    cfg = p.config
    metric = cfg.heatmap_metric or cfg.metric
    axes = plot_axes(p)
    is_log = lambda n: n in p.design.names and p.design.log[p.design.names.index(n)]
    kw = dict(threshold=cfg.threshold if metric == cfg.metric else None, formats=cfg.formats, dpi=cfg.dpi)
    if len(axes) == 2:
        sampled = tuple(n in {r.name for r in cfg.ranges} for n in axes)
        # about two points per cell where an axis is sampled: 6 x 6 bins for 64 points, 24 x 24 from 1152
        bins = int(np.clip(np.sqrt(p.design.n / 2), 4, 24)) if any(sampled) else 24
        return plot_heatmap(table, metric, axes[0], axes[1], out / f"heatmap_{metric}", log=(is_log(axes[0]),
                            is_log(axes[1])), bins=bins, sampled=sampled, **kw)
    if len(axes) == 1:
        return plot_lines(table, metric, axes[0], out / f"lines_{metric}", log=is_log(axes[0]), **kw)
    return []
