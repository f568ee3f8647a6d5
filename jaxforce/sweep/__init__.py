"""Batch robustness sweeps over world and controller parameters (docs/sweeps.md).

A sweep evaluates one or several controllers at every point of a design
(grids and random / Latin-hypercube samples of parameters addressed by
dotted path), chunk by chunk through :class:`jaxforce.batch.Sharded`, and
writes a point table, a summary, plots and a manifest. The modules, in the
order a sweep uses them:

* :mod:`.config`: :class:`SweepConfig`, its TOML form and checks;
* :mod:`.design`: grid axes, sampled ranges, the table of points;
* :mod:`.targets`: what a path addresses, how a point is applied;
* :mod:`.memory`: memory estimates, chunk sizing;
* :mod:`.plan`: :func:`plan`, every check before compiling;
* :mod:`.run`: :func:`run_sweep`, chunks, resume;
* :mod:`.status`, :mod:`.table`, :mod:`.summary`: status classes, point table, statistics;
* :mod:`.files`, :mod:`.plots`, :mod:`.labels`: CSV / NPZ / manifest, figures, axis labels and units;
* :mod:`.bench`: the throughput benchmark.
"""

from .config import METRIC_FIELDS, PLOT_FORMATS, SweepConfig, config_from_dict, load_config, params_files_from_paths
from .design import MAX_POINTS, Axis, Design, Range, build_design, lhs, parse_axis, parse_range
from .files import CSV_MAX_ROWS, load_table, read_csv, result_json, save_npz, write_csv, write_outputs_to
from .labels import label
from .memory import available_memory, bytes_per_point
from .plan import SweepPlan, SweepWarning, plan
from .plots import plot_heatmap, plot_lines, plot_sweep
from .run import SweepResult, run_sweep
from .summary import SUMMARY_METRICS, format_summary, summarize
from .table import point_table
from .targets import ALIASES, DERIVED, NOMINAL_B_FIELDS, PHYSICAL_LIMITS, Target, apply_point, canonical, resolve, sweepable

__all__ = [
    "ALIASES", "Axis", "CSV_MAX_ROWS", "DERIVED", "Design", "MAX_POINTS", "METRIC_FIELDS", "NOMINAL_B_FIELDS",
    "PHYSICAL_LIMITS", "PLOT_FORMATS", "Range", "SUMMARY_METRICS", "SweepConfig", "SweepPlan", "SweepResult", "SweepWarning", "Target",
    "apply_point", "available_memory", "build_design", "bytes_per_point", "canonical", "config_from_dict",
    "format_summary", "label", "lhs", "load_config", "load_table", "params_files_from_paths", "parse_axis",
    "parse_range", "plan", "plot_heatmap", "plot_lines", "plot_sweep", "point_table", "read_csv", "resolve", "result_json",
    "run_sweep", "save_npz", "summarize", "sweepable", "write_csv", "write_outputs_to",
]
