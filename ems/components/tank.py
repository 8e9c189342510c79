"""Fuel and hydrogen tanks: level and range accounting.

References
----------
Seed 002 eq. (9)-(11) and Table 1 (1.8 kg of hydrogen at 350 bar; range
from the hydrogen consumption rate); seed 003 eq. (7) (fuel volume per
100 km from fuel mass and density).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tank:
    """A fuel tank.

    Attributes
    ----------
    capacity_kg : float
        Usable fuel mass when full [kg].
    initial_level : float
        Fill level at the start, as a fraction of the capacity [-].
    """

    capacity_kg: float
    initial_level: float = 1.0


def tank_level(tank: Tank, used_kg: float) -> float:
    """Fill level after using ``used_kg`` of fuel [-] (negative means the tank ran dry)."""
    return tank.initial_level - used_kg / tank.capacity_kg


def fuel_range_km(tank: Tank, used_kg: float, distance_km: float) -> float:
    """Distance a full tank lasts at this run's consumption [km] (inf without fuel use)."""
    if used_kg <= 0:
        return float("inf")
    return tank.capacity_kg / used_kg * distance_km
