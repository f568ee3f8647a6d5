"""What a run of ``jaxforce experiment`` does: :class:`Config`, checked when it is built.

Every check raises :class:`jaxforce.ParameterError` with one line naming the
field, its value and the allowed range, before anything compiles.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jaxforce as jf
import jaxforce.io
from jaxforce.plotting import check_dpi

from . import paper

FORMATS = ("png", "pdf", "svg")
MEMBRANES = ("single_layer", "two_layer")


@dataclasses.dataclass(frozen=True)
class Condition:
    """A world preset with a membrane: one column of the robustness comparison."""

    name: str
    world: str
    membrane: str


@dataclasses.dataclass
class Config:
    """What a run does.

    Attributes:
      out: output folder.
      seeds: number of noise seeds (keys ``PRNGKey(0..seeds-1)``, shared by all
        controllers: common random numbers make the comparison paired).
      duration_scale: multiplies the paper's durations (1: 10 s / 5 s; tests use less).
      world: world preset of the main comparison (``default``).
      controllers: controllers to run.
      params: controller name -> parameter pytree overriding its defaults.
      param_files: controller name -> file the override came from.
      dtype: ``float64`` or ``float32`` (set by the CLI before any computation).
      force: recompute parts even when their files match this config.
      dpi: figure resolution, dots per inch.
      formats: figure file formats (``png``, ``pdf``, ``svg``).
      label: what the gain sets are (``defaults``, or the tuned-set folder), for reports.
    """

    out: Path = Path("experiments/results")
    seeds: int = 8
    duration_scale: float = 1.0
    world: str = "default"
    controllers: tuple[str, ...] = paper.CONTROLLERS
    params: dict[str, Any] = dataclasses.field(default_factory=dict)
    param_files: dict[str, str] = dataclasses.field(default_factory=dict)
    dtype: str = "float64"
    force: bool = False
    dpi: int = 100
    formats: tuple[str, ...] = ("png",)
    label: str = "defaults"

    def __post_init__(self):
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or not 1 <= self.seeds <= 1024:
            raise jf.ParameterError(f"seeds = {self.seeds!r} is outside the allowed range: an integer in [1, 1024]")
        try:
            scale = float(self.duration_scale)
        except (TypeError, ValueError):
            scale = float("nan")
        if not 1e-3 <= scale <= 10.0:  # also refuses NaN; 1e-3 of the paper's 5 s is 5 control steps
            raise jf.ParameterError(f"duration_scale = {self.duration_scale!r} is outside the allowed range "
                                    "[0.001, 10] (0.001: 5 ms of the paper's 5 s runs)")
        if self.world not in jf.WORLD_PRESETS:
            raise jf.ParameterError(f"world preset {self.world!r} is unknown; allowed: {sorted(jf.WORLD_PRESETS)}")
        if self.dtype not in ("float32", "float64"):
            raise jf.ParameterError(f"dtype = {self.dtype!r} is not one of ['float32', 'float64']")
        check_dpi(self.dpi, "experiment")
        fmts = tuple(self.formats)
        bad = [f for f in fmts if f not in FORMATS]
        if not fmts or bad:
            raise jf.ParameterError(f"format = {','.join(fmts)!r} is not a non-empty list of {list(FORMATS)}")
        self.formats = tuple(dict.fromkeys(fmts))
        if not self.controllers:
            raise jf.ParameterError("controllers = '' is empty; allowed: one or more of "
                                    f"{list(paper.CONTROLLERS)}")
        self.controllers = tuple(jf.controller(n).name for n in self.controllers)  # ParameterError if unknown
        for n in self.params:
            if n not in self.controllers:
                raise jf.ParameterError(
                    f"a parameter file for controller {n!r} was given, but this run's controllers are "
                    f"{list(self.controllers)}"
                )
        self.out = Path(self.out)
        self.duration_scale = scale

    def conditions(self) -> tuple[Condition, ...]:
        return (
            Condition("single_layer", self.world, "single_layer"),
            Condition("two_layer", self.world, "two_layer"),
            Condition("harsh", "harsh", "single_layer"),
        )

    def durations(self) -> dict[float, float]:
        """Frequency (Hz) -> simulated duration (s)."""
        return {f: d * self.duration_scale for f, d in paper.DURATIONS.items()}

    def effort_window(self) -> float:
        """The effort sums' window, s (the paper's 5 s, scaled; never longer than the shortest run)."""
        return min(5.0 * self.duration_scale, min(self.durations().values()))

    def params_for(self, name: str):
        return self.params.get(name, jf.controller(name).default_params())

    def as_dict(self) -> dict:
        return {
            "out": str(self.out),
            "label": self.label,
            "seeds": list(range(self.seeds)),
            "duration_scale": self.duration_scale,
            "durations_s": {str(f): d for f, d in self.durations().items()},
            "effort_window_s": self.effort_window(),
            "world": self.world,
            "conditions": [dataclasses.asdict(c) for c in self.conditions()],
            "controllers": list(self.controllers),
            "param_files": dict(self.param_files),
            "params": {n: jf.io.params_to_json(n, self.params_for(n))["params"] for n in self.controllers},
            "dtype": self.dtype,
            "figures": {"dpi": self.dpi, "formats": list(self.formats)},
        }
