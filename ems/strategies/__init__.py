"""Supervisors, selected by name through the registry.

>>> from ems.strategies import get_strategy
>>> get_strategy("thermostatic").name
'thermostatic'
"""

from ems.strategies.base import REGISTRY, Observation, Supervisor, check_applies, get_strategy
from ems.strategies.battery_only import BatteryOnly
from ems.strategies.fixed_power import FixedPower
from ems.strategies.thermostatic import Thermostatic

__all__ = ["REGISTRY", "BatteryOnly", "FixedPower", "Observation", "Supervisor", "Thermostatic",
           "check_applies", "get_strategy"]
