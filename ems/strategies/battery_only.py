"""APU off: the battery supplies everything (BEV, or a hybrid in EV mode)."""

from __future__ import annotations

import numpy as np

from ems.layout import apu_control
from ems.strategies.base import decision_code, register


@register
class BatteryOnly:
    """No APU use: battery-electric operation (seed 002's 'EV mode')."""

    name = "battery_only"
    applies_to = ("bev", "series", "fuel_cell")
    PARAMETERS = ()
    compiled_code = decision_code("apu_off")

    def __init__(self):
        self.params = np.zeros(1)
        self.memory = np.zeros(1)

    def reset(self, plant, initial_soc):
        pass

    def step(self, obs):
        return apu_control()
