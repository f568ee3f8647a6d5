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
        for text in ("MaxAE [mN]", "λ [N/m^nu]", "pass threshold (8)", "diverged", "no run with metrics"):
            assert text in svg, text
        one = {k: v[:4] for k, v in t.items()}
        plots.plot_lines(one, "maxae", "membrane.lam", tmp_path / "l", log=True, threshold=0.008, formats=("svg",))
        svg = (tmp_path / "l.svg").read_text()
        assert "MaxAE [mN]" in svg and "pass threshold" in svg and "diverged (not ok)" in svg
