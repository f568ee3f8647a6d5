"""jaxforce: a differentiable simulator and tuner for learning-based force control.

The public API is what this module re-exports; everything else may move.
"""

from __future__ import annotations

from .world.contact import MEMBRANES, Membrane, contact_force, membrane, safe_pow
from .controllers import (
    ControlAux,
    Controller,
    FeedbackGains,
    Composed,
    Feedback,
    FilterParams,
    LearningParams,
    Measurement,
    RBFNN,
    RBFParams,
    RefSample,
    SMC,
    SMCParams,
    compose,
    controller,
    controller_names,
    grid_centres,
    register as register_controller,
)
from .controllers import MFITSMC, PIDDOB, MFITSMCParams, PIDDOBParams, tde_factor, tde_stable  # baselines
from .world.drive import Drive, drive_output
from .controllers.lyapunov import solve_lyapunov
from .world.plant import BoucWen, Friction, Plant, PlantState
from .reference import Reference, evaluate as reference_at, sinusoid
from .world.sensors import Sensors
from .simulate import (
    LoopState,
    SimOptions,
    SimResult,
    SimulationDiverged,
    Status,
    Trajectory,
    diverged,
    raise_if_diverged,
    simulate,
)
from .simulate import STATUS_NAMES, Diagnosis, StatusThresholds, diagnosed, is_diagnosed, is_diverged  # statuses
from ._xla import flags as xla_env  # entry points call xla_env.apply() before JAX starts
from .validation import ParameterError
from .world.presets import WORLD_PRESETS, World, check_start, world
from . import rundir, units  # noqa: E402  run-folder policy and the parameter-unit registry, for every command
from .io import load_params, read_params_file, save_params  # noqa: E402

from ._version import __version__  # noqa: E402

from .analysis.metrics import Metrics, as_dict as metrics_dict, from_accumulators, metrics  # noqa: E402
from .controllers import check_hurwitz, hurwitz  # noqa: E402
from .analysis.stability import StabilityReport, stability_report  # noqa: E402
from .analysis.certificate import loop_radii, loop_radius, radius_barrier  # noqa: E402
from .sweep import (  # noqa: E402
    Axis,
    Range,
    SweepConfig,
    SweepResult,
    load_config as load_sweep_config,
    plan as plan_sweep,
    run_sweep,
    summarize as summarize_sweep,
)
