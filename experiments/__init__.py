"""The paper's experiments (section IV) reproduced in simulation.

``jaxforce experiment {table1,table2,effort,robustness,figures,all}`` (see
``docs/experiments.md``). This package imports jaxforce's public API and its
batch runner (:mod:`jaxforce.batch`) only:

* :mod:`experiments.paper`: the paper's numbers (Tables I-II, control effort) and claims;
* :mod:`experiments.config`: what a run does (:class:`~experiments.config.Config`, checked when built);
* :mod:`experiments.simulations`: the batched runs (one flat run axis per controller, world and
  duration; metrics from the scan's accumulators);
* :mod:`experiments.parts`: one function per part of a run;
* :mod:`experiments.fingerprint`: whether a part's files were made by this config;
* :mod:`experiments.runner`: a run: parts computed or reused, then ``REPORT.md``; the tuned comparison;
* :mod:`experiments.tuned`, :mod:`experiments.fair`: the tuned gain sets and their report section;
* :mod:`experiments.stats`: mean/spread, tie-aware comparisons and rankings;
* :mod:`experiments.report`: tables (Markdown/CSV/JSON), claim verdicts, ``REPORT.md``;
* :mod:`experiments.figures`: the analogues of the paper's Figs. 6-13;
* :mod:`experiments.cli`: the command line (parsing only).
"""
