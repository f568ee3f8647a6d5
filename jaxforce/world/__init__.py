"""The simulated world: USM plant (eq. 1), Hunt-Crossley contact (eq. 2), drive, sensors, presets.

See docs/model.md for the equations, parameters, units and presets.
"""

from .contact import MEMBRANES, Membrane, a_hc_from_gamma, contact_force, gamma_from_a_hc, membrane
from .drive import Drive
from .plant import BoucWen, Friction, Plant, PlantState
from .presets import TISSUE_BOX, WORLD_PRESETS, World, world
from .sensors import Sensors
