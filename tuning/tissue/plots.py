"""Heatmaps of the oracle map: oracle error, robust set's error and their gap over (lambda, a_hc)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .box import PASS_THRESHOLD

CAP_MN = 1000.0  # colour-scale cap, mN (a run that is not ok is drawn at the cap)


def cells(lam: np.ndarray, a_hc: np.ndarray, v: np.ndarray, bins: tuple[int, int]):
    """Worst (largest) ``v`` per (log lam, a_hc) cell; cell edges. A grid design gives one point per
    cell; an LHS takes the worst of the points (over nu too) in each cell: a cell is below the pass
    threshold only when every tissue sampled in it passes."""
    le = np.geomspace(lam.min(), lam.max(), bins[0] + 1) if bins[0] > 1 else np.array([lam.min() / 1.1, lam.max() * 1.1])
    ae = np.linspace(a_hc.min(), a_hc.max(), bins[1] + 1) if bins[1] > 1 else np.array([a_hc.min() - 1, a_hc.max() + 1])
    i = np.clip(np.searchsorted(le, lam, side="right") - 1, 0, len(le) - 2)
    j = np.clip(np.searchsorted(ae, a_hc, side="right") - 1, 0, len(ae) - 2)
    m = np.full((len(le) - 1, len(ae) - 1), np.nan)
    for a in range(m.shape[0]):
        for b in range(m.shape[1]):
            sel = (i == a) & (j == b)
            if sel.any():
                m[a, b] = np.max(v[sel])
    return le, ae, m


def _bins(design: dict, n: int) -> tuple[int, int]:
    if design["kind"] == "grid":
        return int(design["n_lam"]), int(design["n_a_hc"])
    b = max(2, int(round(np.sqrt(n / 8))))  # ~8 points per cell
    return b, b


def plot_map(res: dict, path: str | Path) -> Path:
    """One row per controller: oracle MaxAE, robust-set MaxAE (mN, log colour, 20 mN contour) and the
    gap robust - oracle (mN), each the per-cell worst (:func:`cells`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.ticker import NullFormatter

    d = res["design"]
    lam = np.asarray(d["columns"]["membrane.lam"], float)
    a = np.asarray(d["columns"]["membrane.a_hc"], float)
    bins = _bins(d, len(lam))
    ctrls = list(res["controllers"])
    fig, axes = plt.subplots(len(ctrls), 3, figsize=(13, 3.3 * len(ctrls)), squeeze=False)
    thr = PASS_THRESHOLD * 1e3
    for r, c in enumerate(ctrls):
        cr = res["controllers"][c]
        orc = np.minimum(np.asarray(cr["oracle"], float) * 1e3, CAP_MN)
        rob = np.minimum(np.asarray(cr["robust"], float) * 1e3, CAP_MN)
        gap = np.maximum(rob - orc, 0.0)
        pr = cr["pass_rate"]
        panels = ((orc, f"{c}: oracle MaxAE [mN] (pass {100 * pr['oracle']:.0f} %)"),
                  (rob, f"{c}: robust set MaxAE [mN] (pass {100 * pr['robust']:.0f} %)"),
                  (gap, f"{c}: gap robust - oracle [mN]"))
        for k, (v, title) in enumerate(panels):
            ax = axes[r, k]
            le, ae, m = cells(lam, a, v, bins)
            norm = LogNorm(vmin=max(0.1 if k == 2 else 1.0, 1e-3), vmax=CAP_MN)
            im = ax.pcolormesh(le, ae, np.clip(m, norm.vmin, None).T, norm=norm, cmap="viridis" if k < 2 else "magma")
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            xc, yc = np.sqrt(le[:-1] * le[1:]), 0.5 * (ae[:-1] + ae[1:])
            for src, style in ((orc, "-"), (rob, "--")):
                _, _, mm = cells(lam, a, src, bins)
                if np.nanmin(mm) < thr < np.nanmax(mm) and min(mm.shape) > 1:
                    ax.contour(xc, yc, mm.T, levels=[thr], colors="w" if k < 2 else "c", linestyles=style,
                               linewidths=1.5)
            ax.set_xlabel("λ [N/m^ν]")
            ax.set_ylabel("a_hc [s/m]")
            ax.set_title(title, fontsize=9)
            fig.colorbar(im, ax=ax)
    fig.suptitle(f"Oracle map ({d['kind']}, {len(lam)} points"
                 + (f", ν = {d['nu']:g}" if d["kind"] == "grid" else ", worst per cell over its points and ν")
                 + f"): contours at the 20 mN pass threshold (solid: oracle, dashed: robust set)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
