"""Figures of jaxforce simulate: the divergence note stays inside its axes, off the axis labels."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from jaxforce import plotting


@pytest.mark.parametrize("t_div", [0.001, 0.025, 0.049])
def test_divergence_note_does_not_cover_the_y_label(monkeypatch, t_div):
    figs = []
    monkeypatch.setattr(plotting, "save", lambda fig, *a, **k: figs.append(fig) or [])
    t = np.arange(51) * 1e-3
    F = np.where(t <= t_div, 1e5 * (1 - t / 0.05), 0.0)
    traj = SimpleNamespace(t=t, F_d=0.1 * np.sin(t), F=F, F_meas=F)
    plotting.plot_tracking(traj, "unused", title="t", diverged_at=t_div, diverged_why="force above force_limit")
    fig = figs[0]
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    ax = fig.axes[0]
    note = next(c for c in ax.texts if c.get_text().startswith("DIVERGED")).get_window_extent(r)
    assert not note.overlaps(ax.yaxis.label.get_window_extent(r))
    assert ax.bbox.x0 <= note.x0 and note.x1 <= ax.bbox.x1  # inside the axes, whichever side of the line


def test_format_lists_refuse_empty_items():
    from jaxforce import ParameterError
    from jaxforce.plotting import parse_formats

    assert parse_formats("PNG,.pdf,png") == ("png", "pdf")
    for spec in ("png,", ",png", "png,,pdf"):  # used to be dropped silently
        with pytest.raises(ParameterError, match="has an empty value"):
            parse_formats(spec)
    with pytest.raises(ParameterError, match="is empty"):
        parse_formats(" , ")
