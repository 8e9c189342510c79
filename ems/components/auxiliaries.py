"""Auxiliary electrical loads: constant and duty-cycled.

References
----------
Seed 000 sec. 2.2: the AGV's air conditioner switches between 0.7 kW (low)
and 1.3 kW (high) at 50 % duty. Seed 002 Table 4: electronics up to 400 W,
heater/demister or A/C 2400 W.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AuxiliaryLoad:
    """Electrical auxiliary load on the DC bus.

    Attributes
    ----------
    constant_power_w : float
        Always-on load [W].
    low_power_w, high_power_w : float
        Duty-cycled load levels [W] (0, 0 for none).
    period_s : float
        Duty-cycle period [s].
    duty : float
        Fraction of each period at the high level [-].
    phase_s : float
        Time at which the first high period starts [s].
    """

    constant_power_w: float = 0.0
    low_power_w: float = 0.0
    high_power_w: float = 0.0
    period_s: float = 600.0
    duty: float = 0.5
    phase_s: float = 0.0


def auxiliary_power_w(aux: AuxiliaryLoad, time_s):
    """Auxiliary power [W] at the given times [s]."""
    t = np.asarray(time_s, float)
    if aux.high_power_w == 0 and aux.low_power_w == 0:
        return np.full(t.shape, float(aux.constant_power_w))
    position = np.mod(t - aux.phase_s, aux.period_s) / aux.period_s
    cycled = np.where(position < aux.duty, aux.high_power_w, aux.low_power_w)
    return aux.constant_power_w + cycled
