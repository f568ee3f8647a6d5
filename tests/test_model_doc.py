"""docs/model.md carries the spec's numbers for a clone to stand alone: they must be the code's."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import jaxforce as jf
from experiments import paper

DOC = Path(__file__).resolve().parents[1] / "docs" / "model.md"


def test_the_paper_table_in_the_model_doc_is_the_codes():
    rows = re.findall(r"^\| (0\.2|0\.5|1) Hz \| (RMSE|MAE|MaxAE) \| ([^\n]+) \|$", DOC.read_text(), re.M)
    assert len(rows) == 9, rows
    for f, metric, cells in rows:
        vals = [float(v) for v in cells.split(" | ")]
        key = {"RMSE": "rmse", "MAE": "mae", "MaxAE": "maxae"}[metric]
        assert vals == [paper.TABLE1[c][float(f)][key] for c in paper.CONTROLLERS], (f, metric)


def test_mfitsmc_needs_a_positive_g_max():
    """g_max = 0 (a plant without input gain) was refused with 'allowed range g_bar > g_max / 2'."""
    with pytest.raises(jf.ParameterError, match=r"g_max = 0 .*\(0, 1e\+09\]"):
        jf.controller("mfitsmc").default_params().replace(g_max=0.0)
