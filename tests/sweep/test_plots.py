"""Sweep plots from a synthetic point table (no simulation): labels with units, threshold, status overlay."""

from __future__ import annotations

import matplotlib
import numpy as np

from jaxforce.sweep import labels, plots
from jaxforce.sweep import status as St


def _table(nx=3, ny=4):
    nu = np.repeat([1.2, 1.25, 1.9][:nx], ny)  # an uneven value list
    lam = np.tile(np.geomspace(5e3, 1e5, ny), nx)
    n = len(nu)
    code = np.zeros(n, np.int64)
    code[0] = sorted(St.diverged_codes())[0]
    maxae = 0.005 + 0.01 * (nu - 1.2) + 1e-7 * lam
    maxae[0] = np.nan
    status = np.array([St.label(c) for c in code], dtype="<U16")
    return {"controller": np.array(["proposed"] * n), "membrane.nu": nu, "membrane.lam": lam, "maxae": maxae,
            "status": status, "status_code": code}


def test_labels_come_from_one_registry():
    assert labels.label("membrane.lam") == "λ [N/m^nu]"  # jaxforce.units
    assert labels.label("membrane.nu") == "ν"
    assert labels.label("params.gains.alpha") == "α [s]"
    assert labels.label("membrane.a_hc") == "a_hc [s/m]"
    assert labels.label("maxae") == "MaxAE [mN]" and labels.scale("maxae") == 1e3
    assert labels.label("no.such.path") == "no.such.path" and labels.scale("no.such.path") == 1.0


def test_value_list_cells_never_vanish():
    v = np.array([1e-6, 1e-6, 0.1, 5.0, 0.1])
    edges, idx, ticks, names, scale = plots._axis_cells(v, log=False, bins=24)
    np.testing.assert_array_equal(np.diff(edges), [1.0, 1.0, 1.0])  # one even cell per value
    np.testing.assert_array_equal(idx, [0, 0, 1, 2, 1])
    assert names == ["1e-06", "0.1", "5"] and scale == "linear"


def test_overlay_marks_cells_where_most_runs_are_not_ok():
    xi, yi = np.array([0, 0, 0, 1]), np.array([0, 0, 0, 0])
    status = np.array(["limit_cycle", "limit_cycle", "ok", "ok"])
    z = np.array([1.0, 2.0, 3.0, 4.0])
    mean, overlay = plots._cells(xi, yi, (2, 1), z, np.zeros(4, bool), status)
    assert overlay == {(0, 0): "limit_cycle"}
    np.testing.assert_allclose(mean[:, 0], [2.0, 4.0])  # diagnosed runs keep their metrics
    mean, overlay = plots._cells(xi, yi, (2, 1), z, np.array([True, True, True, False]), np.array(["diverged"] * 3 + ["ok"]))
    assert np.isnan(mean[0, 0]) and overlay == {(0, 0): "diverged"}


def test_heatmap_and_lines_files(tmp_path):
    t = _table()
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        files = plots.plot_heatmap(t, "maxae", "membrane.nu", "membrane.lam", tmp_path / "h", log=(False, True),
                                   threshold=0.008, formats=("png", "svg"), dpi=50)
        svg = (tmp_path / "h.svg").read_text()
        assert [f.name for f in files] == ["h.png", "h.svg"]
        for text in ("MaxAE [mN]", "λ [N/m^nu]", "pass threshold (8 mN)", "diverged", "no run with metrics"):
            assert text in svg, text
        one = {k: v[:4] for k, v in t.items()}
        plots.plot_lines(one, "maxae", "membrane.lam", tmp_path / "l", log=True, threshold=0.008, formats=("svg",))
        svg = (tmp_path / "l.svg").read_text()
        assert "MaxAE [mN]" in svg and "pass threshold (8 mN)" in svg and "diverged (not ok)" in svg


def _lhs_table(n=64):
    u = np.random.default_rng(0).random((n, 2))
    lam, a_hc = 5e3 * 20.0 ** u[:, 0], 5.0 + 95.0 * u[:, 1]
    return {"controller": np.array(["proposed"] * n), "membrane.lam": lam, "membrane.a_hc": a_hc,
            "maxae": 0.002 + 0.03 * u[:, 1], "status": np.array(["ok"] * n, dtype="<U16"),
            "status_code": np.zeros(n, np.int64)}


def _drawn_heatmap(monkeypatch, table, x, y, **kw):
    """The figure plot_heatmap draws and its renderer (drawn, not saved)."""
    figs = []
    monkeypatch.setattr(plots, "_save", lambda fig, *a: fig.canvas.draw() or figs.append((fig, fig.canvas.get_renderer())))
    plots.plot_heatmap(table, "maxae", x, y, "unused", **kw)
    return figs[0]


def _overlapping(texts, renderer):
    boxes = [t.get_window_extent(renderer) for t in texts if t.get_visible() and t.get_text()]
    return [(a, b) for i, a in enumerate(boxes) for b in boxes[i + 1:] if a.overlaps(b)]


def test_heatmap_tick_labels_are_few_and_do_not_overlap(monkeypatch):
    # 64 LHS samples (each axis a list of 64 values) and a 9 x 15 grid: the audit's unreadable strips
    grid = {"controller": np.array(["proposed"] * 135), "sensors.force_noise": np.repeat(np.linspace(0, 2e-3, 9), 15),
            "membrane.lam": np.tile(np.geomspace(5e3, 1e5, 15), 9), "maxae": np.linspace(0.003, 0.03, 135),
            "status": np.array(["ok"] * 135, dtype="<U16"), "status_code": np.zeros(135, np.int64)}
    for table, x, y in ((_lhs_table(), "membrane.lam", "membrane.a_hc"), (grid, "sensors.force_noise", "membrane.lam")):
        fig, r = _drawn_heatmap(monkeypatch, table, x, y, threshold=0.02, dpi=300)
        ax = fig.axes[0]
        assert not _overlapping(ax.get_xticklabels(), r) and not _overlapping(ax.get_yticklabels(), r)
        assert len(ax.get_xticks()) <= 6 and len(ax.get_yticks()) <= 9
        assert fig.legends and not any(ax.xaxis.label.get_window_extent(r).overlaps(leg.get_window_extent(r))
                                       for leg in fig.legends)  # the legend sits below the x label


def test_no_threshold_contour_around_lone_cells(monkeypatch):
    # an LHS design: every cell with metrics is alone; a contour around each would look like a marker
    fig, _ = _drawn_heatmap(monkeypatch, _lhs_table(), "membrane.lam", "membrane.a_hc", threshold=0.02)
    assert not any(len(p.vertices) for c in fig.axes[0].collections if hasattr(c, "levels") for p in c.get_paths())
    assert not any("pass threshold" in t.get_text() for leg in fig.legends for t in leg.get_texts())


def test_sampled_axes_are_binned_however_few_their_points():
    """An LHS of 64 points has 64 distinct values per axis; drawn cell by cell, as a grid axis of 64 values
    is, its heatmap was a sparse diagonal of one-point cells in a grey field."""
    from jaxforce.sweep.plots import _axis_cells

    v = np.exp(np.random.default_rng(0).uniform(np.log(5e3), np.log(1e5), 64))
    edges, idx, ticks, _, scale = _axis_cells(v, True, 6, sampled=True)
    assert len(edges) == 7 and ticks is None and scale == "log" and set(idx) <= set(range(6))
    assert len(_axis_cells(v, True, 6)[0]) == 65  # a grid axis of the same values: one cell per value
