"""Controllers over the tissue box (issue 16, parts 4-5): box pass rates, robust box sets, the oracle map.

Modules: :mod:`.box` (the box, its LHS sample, pass rate and status classes through
:func:`jaxforce.run_sweep`), :mod:`.summary` (defaults vs robust sets, ``summary.json``/``.md``),
:mod:`.oracle` (per-point tuning on :func:`tuning.batched.tune_batched`), :mod:`.mapping` (the map),
:mod:`.plots` (heatmaps), :mod:`.cli` (``jaxforce map``), :mod:`.box_cli` (``jaxforce box``).
The robust sets are tuned by ``jaxforce tune --config tuning/configs/tissue_box_<controller>.toml``.
See ``docs/tissue-box.md``.
"""
