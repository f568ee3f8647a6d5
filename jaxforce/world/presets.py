"""The simulated world: plant, membrane, sensors and timing, with presets.

Presets (spec section 3):

* ``default``: the plant, sensors and timing of the spec, one-sample delay.
* ``ideal``: no noise, no quantisation, no delay, no dead zone.
* ``harsh``: LuGre friction with stiction (F_s = 0.12 N > F_c = 0.05 N,
  bristle stiffness 1e5 N/m, its bristle state updated exactly after each substep), 2 mN force noise,
  100 Hz amplifier low-pass, 0.5 V dead zone, one-sample delay.
"""

from __future__ import annotations

import math

from .._pytree import pytree, static_field
from .contact import Membrane, membrane
from .drive import Drive
from .plant import Friction, Plant
from .sensors import Sensors
from ..validation import ParameterError, check_int, check_range


@pytree
class World:
    """Everything outside the controller.

    Attributes:
      plant: USM plant (eq. 1).
      membrane: Hunt-Crossley membrane (eq. 2).
      sensors: force sensor and encoder.
      Ts: controller sample time, s (structure: fixes the step count).
      substeps: RK4 substeps per sample (structure).
      delay: computational delay in samples (structure): ``u`` computed from
        the samples at step k is applied from step k + delay.
    """

    plant: Plant = Plant()
    membrane: Membrane = Membrane()
    sensors: Sensors = Sensors()
    Ts: float = static_field(1e-3)
    substeps: int = static_field(10)
    delay: int = static_field(1)

    def __post_init__(self):
        check_range("World", "Ts", self.Ts, 0.0, 1.0, lo_open=True)
        check_int("World", "substeps", self.substeps, 1, 1000)
        check_int("World", "delay", self.delay, 0, 100)


def _default() -> World:
    return World()


def _ideal() -> World:
    return World(
        plant=Plant(drive=Drive(u_dz=0.0, dac_step=0.0)),
        sensors=Sensors(force_noise=0.0, encoder_res=0.0),
        delay=0,
    )


def _harsh() -> World:
    return World(
        plant=Plant(
            drive=Drive(u_dz=0.5),
            friction=Friction(F_c=0.05, F_s=0.12, sigma0=1e5, sigma1=30.0, model="lugre"),
        ),
        sensors=Sensors(force_noise=2e-3, amp_cutoff=100.0, amp_filter=True),
        delay=1,
    )


WORLD_PRESETS = {"default": _default, "ideal": _ideal, "harsh": _harsh}


def world(preset: str = "default", membrane_preset: str = "single_layer", **overrides) -> World:
    """A complete world preset with a membrane preset.

    Args:
      preset: ``default``, ``ideal`` or ``harsh``.
      membrane_preset: ``single_layer`` or ``two_layer``.
      **overrides: fields of :class:`World` to replace (``substeps``, ``delay``, ...).
    """
    if preset not in WORLD_PRESETS:
        raise ParameterError(f"world preset {preset!r} is unknown; allowed: {sorted(WORLD_PRESETS)}")
    w = WORLD_PRESETS[preset]().replace(membrane=membrane(membrane_preset))
    return w.replace(**overrides) if overrides else w


def check_start(w: World, x0) -> None:
    """Raise :class:`ParameterError` unless the initial position ``x0`` (m) lies in the stage's travel.

    ``w.plant.travel`` is ``(x_min, x_max)`` around the membrane surface
    (+-10 mm by default); a start outside it is not a stage this plant has.
    Call it before simulating: the closed loop would run and diverge.
    """
    lo, hi = w.plant.travel
    try:
        v = float(x0)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(x0, bool) or not math.isfinite(v):
        raise ParameterError(f"x0 = {x0!r} is not finite; allowed: a position (m) in the stage travel "
                             f"[{lo:g}, {hi:g}] m (Plant.travel)")
    if not lo <= v <= hi:
        raise ParameterError(f"x0 = {v:g} m is outside the stage travel [{lo:g}, {hi:g}] m (Plant.travel, "
                             "around the membrane surface x = 0)")


TISSUE_BOX: dict[str, tuple[float, float, bool]] = {
    "membrane.lam": (5e3, 1e5, True),
    "membrane.a_hc": (5.0, 100.0, False),
    "membrane.nu": (1.2, 1.9, False),
}
"""The spec's plausible tissue ranges, ``path: (lo, hi, log-uniform)``: stiffness ``lam`` in N/m^nu
(log-uniform), Hunt-Crossley damping ratio ``a_hc`` in s/m (``gamma = 1.5 a_hc lam``, uniform), exponent
``nu`` (uniform) (docs/model.md). The one definition of the box: the robust tuner's membrane sampler
(``tuning.objective.sample_membranes``) and the box pass rate (``tuning.tissue.box``) both draw from it."""
